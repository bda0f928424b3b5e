"""Real-world dimensions the wide object library samples from, one named table per category.

Every figure is a manufacturer's published dimension or a standard's nominal size, in millimetres (angles in
degrees); docs/object_library.md lists each with its source and says what the library leaves out. A generator
picks one row, jitters it by the row's tolerance and builds the object at that size, so proportions and
metric size come together (a ramekin is small and a salad bowl large), and ``meta["size_m"]`` is the
instance's real bbox diagonal in metres.
"""

from __future__ import annotations

#: Relative jitter applied to a row's dimensions (manufacturing spread plus the products between rows).
DIMENSION_JITTER = 0.04

# ---------------------------------------------------------------------------------------------------- cans
#: Beverage cans (Ball / Crown / Ardagh published specifications): name -> (body diameter, height, end
#: diameter). The 202 end (2 2/16 in) is the common lid; slim and sleek cans neck down less.
DRINK_CANS: dict[str, tuple[float, float, float]] = {
    "250 ml slim": (53.0, 134.0, 50.0),
    "250 ml standard": (66.0, 92.0, 54.0),
    "330 ml standard": (66.0, 115.0, 54.0),
    "330 ml sleek": (58.0, 146.0, 54.0),
    "355 ml standard": (66.0, 122.0, 54.0),
    "355 ml sleek": (58.0, 157.0, 54.0),
    "440 ml": (66.0, 146.0, 54.0),
    "473 ml": (66.0, 157.0, 54.0),
    "500 ml": (66.0, 168.0, 54.0),
}
#: Food cans: US can-size designations (first digit inches, next two sixteenths: 211 = 2 11/16 in, exact by
#: the notation) and European metric cans: name -> (body diameter, height). Flat tins (tuna 307x113, h/d 0.5)
#: are left out.
FOOD_CANS: dict[str, tuple[float, float]] = {
    "202x204 (6 oz paste)": (54.0, 57.2),
    "211x300 (8 oz)": (68.3, 76.2),
    "211x400 (No. 1 tall, condensed soup)": (68.3, 101.6),
    "300x407 (No. 300)": (76.2, 112.7),
    "303x406 (No. 303)": (81.0, 111.1),
    "307x409 (No. 2)": (87.3, 115.9),
    "401x411 (No. 2 1/2)": (103.2, 119.1),
    "EU 73x58 (212 ml)": (73.0, 58.0),
    "EU 73x110 (425 ml)": (73.0, 110.0),
    "EU 99x119 (850 ml)": (99.0, 119.0),
}
#: Share of beverage cans among cans.
DRINK_CAN_SHARE = 0.55
#: Beverage can details: neck height, countersink (lid recess) depth, bottom dome depth, standing-ring
#: diameter over body diameter, pull-tab length.
DRINK_NECK_MM = (8.0, 14.0)
DRINK_COUNTERSINK_MM = (5.5, 7.0)
DRINK_DOME_MM = (8.0, 11.0)
DRINK_STANDING_RING = (0.72, 0.8)
PULL_TAB_MM = (18.0, 22.0)
#: Food can details: double-seam height and how far it stands out, body beads (count, depth), lid recess.
SEAM_HEIGHT_MM = (2.8, 3.4)
SEAM_PROUD_MM = (0.8, 1.6)
FOOD_BEADS = (0, 14)
FOOD_BEAD_DEPTH_MM = (0.6, 1.4)
FOOD_LID_RECESS_MM = (2.5, 4.5)
#: Share of food cans with an easy-open (ring pull) end; and of labelled (paper) vs lithographed/plain cans.
FOOD_RING_PULL_SHARE = 0.5
FOOD_PAPER_LABEL_SHARE = 0.75

# ------------------------------------------------------------------------------------------------- bottles
#: Bottles: name -> (style, capacity ml, body diameter, height, neck diameter at the finish). Wine bottles:
#: the traditional shapes at 750 ml (Bordeaux, Burgundy, hock/flute, champagne) and the 375 ml half;
#: beer: longneck, steinie, Euro NRW; water: PET; sauces: ketchup, hot sauce, soy, squat condiment bottles.
BOTTLES: dict[str, tuple[str, float, float, float, float]] = {
    "wine Bordeaux 750 ml": ("wine", 750, 76.0, 300.0, 29.5),
    "wine Burgundy 750 ml": ("wine", 750, 82.0, 300.0, 29.5),
    "wine hock 750 ml": ("wine", 750, 75.0, 350.0, 29.5),
    "champagne 750 ml": ("wine", 750, 88.0, 300.0, 30.0),
    "wine half 375 ml": ("wine", 375, 64.0, 240.0, 28.0),
    "beer longneck 355 ml": ("beer", 355, 61.0, 230.0, 26.0),
    "beer steinie 330 ml": ("beer", 330, 64.0, 192.0, 26.0),
    "beer NRW 500 ml": ("beer", 500, 71.0, 255.0, 26.0),
    "water PET 330 ml": ("water", 330, 58.0, 170.0, 28.0),
    "water PET 500 ml": ("water", 500, 65.0, 210.0, 28.0),
    "water PET 1.5 l": ("water", 1500, 90.0, 320.0, 28.0),
    "ketchup 397 g": ("sauce", 340, 75.0, 190.0, 35.0),
    "hot sauce 60 ml": ("sauce", 60, 33.0, 110.0, 18.0),
    "soy sauce 150 ml": ("sauce", 150, 48.0, 150.0, 22.0),
    "condiment squat 250 ml": ("sauce", 250, 72.0, 130.0, 38.0),
    "olive oil 500 ml": ("oil", 500, 62.0, 280.0, 28.0),
}

# --------------------------------------------------------------------------------------------------- bowls
#: Bowls: name -> (rim diameter, height, wall kind): straight (ramekin), round (hemispherical), flared
#: (conical) walls. Typical catalogue sizes of each kind, rounded (no single manufacturer's line).
BOWLS: dict[str, tuple[float, float, str]] = {
    "ramekin 7.5 cm": (75.0, 40.0, "straight"),
    "ramekin 10 cm": (100.0, 50.0, "straight"),
    "dip bowl": (90.0, 35.0, "round"),
    "rice bowl": (115.0, 60.0, "round"),
    "cereal bowl": (150.0, 65.0, "round"),
    "soup bowl": (165.0, 70.0, "flared"),
    "pasta bowl": (230.0, 55.0, "flared"),
    "mixing bowl": (240.0, 120.0, "round"),
    "salad bowl": (280.0, 110.0, "flared"),
}
BOWL_WALL_MM = (3.0, 7.0)

# ---------------------------------------------------------------------------------------------------- mugs
#: Mugs and cups: name -> (rim diameter, height, body kind). Sublimation-blank specifications for the
#: standard mugs (11 oz 82x96, 15 oz 86x115), catalogue sizes for the rest.
MUGS: dict[str, tuple[float, float, str]] = {
    "espresso cup 80 ml": (60.0, 58.0, "straight"),
    "cappuccino cup 180 ml": (90.0, 70.0, "bell"),
    "camp mug 350 ml": (90.0, 80.0, "straight"),
    "standard mug 11 oz": (82.0, 96.0, "straight"),
    "large mug 15 oz": (86.0, 115.0, "straight"),
    "conical mug 12 oz": (90.0, 100.0, "conical"),
    "barrel mug 14 oz": (80.0, 105.0, "barrel"),
    "latte mug 17 oz": (80.0, 150.0, "straight"),
}
#: Handle shapes: C (round), D (squared), ear (teardrop, top-heavy), angular (straight struts), and a small
#: one-finger loop; attachment heights as fractions of the body height (top, bottom), reach (mm) and section
#: thickness (mm). Design ranges that cover common products, not a measured survey (docs/object_library.md).
HANDLE_SHAPES: tuple[str, ...] = ("C", "D", "ear", "angular", "loop")
HANDLE_TOP_FRAC = (0.7, 0.92)
HANDLE_BOTTOM_FRAC = {"C": (0.12, 0.3), "D": (0.08, 0.2), "ear": (0.4, 0.6), "angular": (0.1, 0.3),
                      "loop": (0.45, 0.65)}  # fmt: skip
HANDLE_REACH_MM = (18.0, 35.0)
HANDLE_THICK_MM = (7.0, 14.0)

# ------------------------------------------------------------------------------------------------- cameras
#: Cameras: name -> (style, width, height, depth of the body, lens diameter, lens length); manufacturers'
#: published body dimensions (W x H x D) and the typical lens mounted.
CAMERAS: dict[str, tuple[str, float, float, float, float, float]] = {
    "compact (Canon IXUS 185)": ("compact", 95.2, 54.3, 22.1, 30.0, 6.0),
    "premium compact (Sony RX100 VII)": ("compact", 101.6, 58.1, 42.8, 42.0, 12.0),
    "premium compact (Canon G7 X III)": ("compact", 105.5, 60.9, 41.4, 44.0, 10.0),
    "fixed-lens (Fujifilm X100V)": ("rangefinder", 128.0, 74.8, 53.3, 50.0, 20.0),
    "rangefinder (Leica M11 + 35 mm)": ("rangefinder", 139.0, 80.0, 38.5, 52.0, 35.0),
    "mirrorless (Sony a6400 + kit)": ("mirrorless", 120.0, 66.9, 59.7, 64.0, 30.0),
    "mirrorless (Canon EOS R6 + 24-105)": ("mirrorless", 138.4, 97.5, 88.4, 83.5, 107.3),
    "DSLR (Nikon D3500 + 18-55)": ("dslr", 124.0, 97.0, 69.5, 64.5, 62.5),
    "DSLR (Canon EOS 250D + 50 mm)": ("dslr", 122.4, 92.6, 69.8, 69.2, 39.3),
    "DSLR (Canon EOS 90D + 18-135)": ("dslr", 140.7, 104.8, 76.8, 77.0, 96.0),
    "DSLR (Nikon D850 + 24-70)": ("dslr", 146.0, 124.0, 78.5, 88.0, 154.5),
    "action camera (GoPro HERO12)": ("action", 71.8, 50.8, 33.6, 22.0, 8.0),
    "instant camera (Instax Mini 12)": ("instant", 104.0, 122.0, 66.6, 56.0, 14.0),
}

# ------------------------------------------------------------------------------------------------- laptops
#: Laptops: name -> (width, depth, closed thickness) from the manufacturers' spec sheets, 11.6 in to 17.3 in.
LAPTOPS: dict[str, tuple[float, float, float]] = {
    "11.6 in Chromebook": (292.0, 204.0, 20.0),
    "13.3 in Dell XPS 13": (295.7, 198.7, 14.8),
    "13.6 in MacBook Air M2": (304.1, 215.0, 11.3),
    "13.5 in Surface Laptop (3:2)": (308.0, 223.0, 14.5),
    "14 in MacBook Pro": (312.6, 221.2, 15.5),
    "14 in ThinkPad T14": (317.7, 226.9, 17.9),
    "15.6 in ASUS TUF F15": (359.0, 256.0, 24.9),
    "16 in MacBook Pro": (355.7, 248.1, 16.8),
    "17.3 in MSI Katana 17": (398.0, 273.0, 25.2),
}
#: Lid angle (degrees between base and screen): mostly the working range, sometimes half-open or flat
#: (many business hinges open to 180): (probability, low, high) per mode.
LID_ANGLE_MODES: tuple[tuple[float, float, float], ...] = ((0.7, 95.0, 135.0), (0.2, 45.0, 95.0),
                                                           (0.1, 135.0, 180.0))  # fmt: skip
#: Screen bezel (mm) and lid thickness as a share of the closed thickness.
BEZEL_MM = (4.0, 20.0)
LID_SHARE = (0.3, 0.42)
