"""Background and support-plane textures (the photographs scikit-image ships, plus procedural materials), and
the wide object library's printed labels cut from the freely licensed photographs of ``LABEL_PHOTOS``.

The photographs play the role of CAMERA25's real backgrounds (its "mixed reality" frames); procedural wood,
noise, tiles and tinted stone textures cover table tops. Everything is drawn from a NumPy generator so a scene
seed fixes the texture exactly.

Colour jitter and tints are per-channel maps of 8-bit values, applied as lookup tables (``cv2.LUT``) rather
than float arithmetic over every texel. The wood-grain and smooth-noise *fields* (the costly Gaussian
filtering) come from a bank of ``FIELD_BANK_SIZE`` fields per kind, each generated from its own fixed seed
(``field_bank``: the same in every process and run), and a frame's generator picks the field and its colours;
so a frame is still fixed by its seed, independently of workers or of the order frames are made.
"""

from __future__ import annotations

from functools import cache, lru_cache

import cv2
import numpy as np
from scipy import ndimage

#: scikit-image sample photographs used as background walls (all bundled with the package, no download).
PHOTO_NAMES: tuple[str, ...] = (
    "astronaut",
    "coffee",
    "chelsea",
    "rocket",
    "hubble_deep_field",
    "immunohistochemistry",
    "camera",
    "coins",
    "moon",
    "page",
    "text",
    "clock",
    "colorwheel",
)
#: Grey scikit-image textures, tinted at random, used for table tops.
SURFACE_NAMES: tuple[str, ...] = ("brick", "grass", "gravel")


@cache
def _skimage_image(name: str) -> np.ndarray:
    import skimage.data

    img = np.asarray(getattr(skimage.data, name)())
    if img.dtype == bool:
        img = img.astype(np.uint8) * 255
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = img[..., :3].astype(np.uint8)
    img.setflags(write=False)
    return img


def _apply_lut(img: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Per-channel lookup: img (H, W, 3) uint8, lut (256, 3) float (clipped to 0..255, truncated) -> uint8."""
    table = np.clip(lut, 0, 255).astype(np.uint8).reshape(1, 256, 3)
    return cv2.LUT(np.ascontiguousarray(img), table)


_LEVELS = np.arange(256, dtype=np.float32)[:, None]  # (256, 1): every 8-bit value, as the texels are


def photo(rng: np.random.Generator) -> np.ndarray:
    """A random scikit-image photograph (H, W, 3) uint8, randomly flipped and colour-jittered."""
    img = _skimage_image(PHOTO_NAMES[rng.integers(len(PHOTO_NAMES))])
    if rng.random() < 0.5:
        img = cv2.flip(img, 1)
    gain = rng.uniform(0.6, 1.2, size=3).astype(np.float32)
    return _apply_lut(img, _LEVELS * gain + rng.uniform(-20, 20))


def _tint(gray: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A grey (H, W, 3) uint8 image (equal channels) times a random colour."""
    base = rng.uniform(0.3, 1.0, size=3)
    return _apply_lut(gray, _LEVELS / 255.0 * base * 255.0)


def _smooth_noise(rng: np.random.Generator, size: int, sigma: float) -> np.ndarray:
    noise = ndimage.gaussian_filter(rng.normal(size=(size, size)), sigma, mode="wrap")
    return (noise - noise.min()) / max(float(np.ptp(noise)), 1e-9)


#: Procedural fields per kind in ``field_bank`` (wood grain, smooth noise).
FIELD_BANK_SIZE = 64
_FIELD_KINDS = ("wood", "noise")


@lru_cache(maxsize=2 * FIELD_BANK_SIZE)
def field_bank(kind: str, index: int, size: int = 256) -> np.ndarray:
    """Field ``index`` of a kind: (size, size) uint8, 0..255 from dark to light; a pure function of its arguments.

    wood: sinusoidal rings (random frequency) warped by smooth noise, plus fine noise; noise: smooth noise of a
    random blur radius (1..8 texels), wrapping around at the edges.
    """
    rng = np.random.default_rng(np.random.SeedSequence([_FIELD_KINDS.index(kind), int(index), int(size)]))
    if kind == "wood":
        x = np.arange(size)[None, :] / size
        warp = _smooth_noise(rng, size, size / 16)
        rings = np.sin((x * rng.uniform(8, 20) + warp * rng.uniform(2, 5)) * 2 * np.pi) * 0.5 + 0.5
        t = 0.65 * rings + 0.35 * _smooth_noise(rng, size, 1.5)
    else:
        t = _smooth_noise(rng, size, rng.uniform(1, 8))
    field = np.rint(t * 255.0).astype(np.uint8)
    field = np.repeat(field[:, :, None], 3, axis=2)
    field.setflags(write=False)
    return field


def wood(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Procedural wood grain (size, size, 3) uint8: a grain field of the bank between random light/dark tones."""
    field = field_bank("wood", int(rng.integers(FIELD_BANK_SIZE)), size)
    light = np.array(rng.uniform([150, 95, 50], [225, 170, 120]))
    dark = light * rng.uniform(0.45, 0.7)
    return _apply_lut(field, dark + (light - dark) * (_LEVELS / 255.0))


def tiles(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Checker/tile pattern with grout lines (size, size, 3) uint8."""
    n = int(rng.integers(2, 8))
    cell = np.arange(size) * n // size
    a, b = rng.uniform(40, 230, size=3), rng.uniform(40, 230, size=3)
    img = np.where(((cell[:, None] + cell[None, :]) % 2 == 0)[..., None], a, b)
    line = np.arange(size) % (size // n) < 2
    img[line[:, None] | line[None, :]] = rng.uniform(60, 200)
    return img.astype(np.uint8)


def noise_surface(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Smooth coloured noise (size, size, 3) uint8, like a worn table or fabric."""
    field = field_bank("noise", int(rng.integers(FIELD_BANK_SIZE)), size)
    base = rng.uniform(40, 220, size=3)
    return _apply_lut(field, base * (0.7 + 0.6 * (_LEVELS / 255.0)))


def surface(rng: np.random.Generator) -> np.ndarray:
    """A random table-top texture (H, W, 3) uint8."""
    kind = rng.integers(5)
    if kind == 0:
        return wood(rng)
    if kind == 1:
        return tiles(rng)
    if kind == 2:
        return noise_surface(rng)
    if kind == 3:
        return _tint(_skimage_image(SURFACE_NAMES[rng.integers(len(SURFACE_NAMES))]), rng)
    return photo(rng)


# ------------------------------------------------------------------------------ photographic labels (wide)

#: Photographs the wide object library prints on labels and mugs: (package, file) -> licence, as the packages
#: state it (docs/object_library.md, "Label photographs"). Only freely usable images are listed.
LABEL_PHOTOS: dict[str, tuple[str, str, str]] = {
    "astronaut": ("skimage", "astronaut.png", "public domain (NASA)"),
    "coffee": ("skimage", "coffee.png", "CC0 (Rachel Michetti)"),
    "chelsea": ("skimage", "chelsea.png", "CC0 (Stefan van der Walt)"),
    "rocket": ("skimage", "rocket.jpg", "public domain (SpaceX)"),
    "hubble_deep_field": ("skimage", "hubble_deep_field.jpg", "public domain (NASA)"),
    "immunohistochemistry": ("skimage", "ihc.png", "no known copyright restrictions (CMMI)"),
    "coins": ("skimage", "coins.png", "no known copyright restrictions (Brooklyn Museum)"),
    "camera": ("skimage", "camera.png", "CC0 (Lav Varshney)"),
    "clock": ("skimage", "clock_motion.png", "public domain (Stefan van der Walt)"),
    "horse": ("skimage", "horse.png", "CC0 (Andreas Preuss)"),
    "brick": ("skimage", "brick.png", "CC0 (CC0Textures)"),
    "grass": ("skimage", "grass.png", "CC0 (DeviantArt, linolafett)"),
    "gravel": ("skimage", "gravel.png", "CC0 (CC0Textures)"),
    "grace_hopper": ("matplotlib", "grace_hopper.jpg", "public domain (U.S. Navy photograph)"),
}


def label_photo_path(name: str):
    """Path of a ``LABEL_PHOTOS`` image file inside its installed package."""
    from pathlib import Path

    package, filename, _ = LABEL_PHOTOS[name]
    if package == "skimage":
        import skimage.data

        return Path(skimage.data.__file__).parent / filename
    import matplotlib

    return Path(matplotlib.get_data_path()) / "sample_data" / filename


@cache
def label_photo(name: str) -> np.ndarray:
    """A ``LABEL_PHOTOS`` image (H, W, 3) uint8 RGB, read-only (grey images replicated, binary ones as 0/255)."""
    from shapo_cli.io.images import read_color

    img = read_color(label_photo_path(name))
    if name == "horse":  # a 0/1 silhouette stored as 8-bit: stretch it to black on white
        img = np.where(img > 0, np.uint8(255), np.uint8(0))
    img.setflags(write=False)
    return img


def label_photo_digests() -> dict[str, str]:
    """sha256 (16 hex) of every ``LABEL_PHOTOS`` file, so that a package release that changes one is noticed."""
    import hashlib

    return {n: hashlib.sha256(label_photo_path(n).read_bytes()).hexdigest()[:16] for n in LABEL_PHOTOS}


#: Photographs in colour, drawn for labels three times as often as the grey ones (which are printed duotone).
_COLOUR_PHOTOS = ("astronaut", "coffee", "chelsea", "rocket", "hubble_deep_field", "immunohistochemistry",
                  "grace_hopper")  # fmt: skip
_SYLLABLES = ("ka", "lo", "mi", "ra", "to", "ve", "su", "na", "po", "de", "li", "bo", "fa", "zu", "ne", "ti")


def photo_crop(rng: np.random.Generator, aspect: float, height: int) -> np.ndarray:
    """A crop of a ``LABEL_PHOTOS`` image of width/height ``aspect``, resized to (height, ~aspect*height, 3).

    Colour photographs come three times as often as grey ones; grey ones are printed duotone (dark ink to a
    light paper colour), colour ones get a gain and offset jitter; half are mirrored.
    """
    weights = np.array([3.0 if n in _COLOUR_PHOTOS else 1.0 for n in LABEL_PHOTOS])
    name = list(LABEL_PHOTOS)[rng.choice(len(LABEL_PHOTOS), p=weights / weights.sum())]
    img = label_photo(name)
    h, w = img.shape[:2]
    frac = rng.uniform(0.35, 1.0)
    ch = int(max(16, frac * min(h, w / aspect)))
    cw = int(max(16, min(w, ch * aspect)))
    y0, x0 = int(rng.integers(0, h - ch + 1)), int(rng.integers(0, w - cw + 1))
    crop = img[y0 : y0 + ch, x0 : x0 + cw]
    if rng.random() < 0.5:
        crop = crop[:, ::-1]
    width = max(4, round(height * aspect))
    crop = cv2.resize(np.ascontiguousarray(crop), (width, height), interpolation=cv2.INTER_AREA)
    if name in _COLOUR_PHOTOS:
        gain = rng.uniform(0.8, 1.2, size=3).astype(np.float32)
        return _apply_lut(crop, _LEVELS * gain + rng.uniform(-15, 15))
    dark = rng.uniform(0, 90, size=3)
    light = rng.uniform(170, 255, size=3)
    return _apply_lut(crop, dark + (light - dark) * (_LEVELS / 255.0))


def _brand(rng: np.random.Generator) -> str:
    n = int(rng.integers(2, 4))
    word = "".join(_SYLLABLES[i] for i in rng.integers(len(_SYLLABLES), size=n))
    return word.upper() if rng.random() < 0.6 else word.capitalize()


def print_label(rng: np.random.Generator, aspect: float, height: int = 192) -> np.ndarray:
    """A printed product label (height, ~aspect*height, 3) uint8 RGB: a photograph, a brand name, fine print.

    ``aspect`` is the label's width over its height (a wrap-around can label: circumference over band height).
    Layouts: the photograph over the whole label under a title band; a photo panel on a paper ground; or a
    photo band between two coloured bands. Text is real glyphs (OpenCV's Hershey fonts), so at close range a
    label reads as print rather than as blotches.
    """
    aspect = float(np.clip(aspect, 0.3, 8.0))
    width = max(8, round(height * aspect))
    paper = rng.uniform([150, 150, 150], [255, 255, 255]) if rng.random() < 0.5 else rng.uniform(0, 255, 3)
    img = np.empty((height, width, 3), np.uint8)
    img[:] = np.clip(paper, 0, 255).astype(np.uint8)
    layout = rng.choice(["full", "panel", "band"])
    if layout == "full":
        img[:] = photo_crop(rng, width / height, height)
    elif layout == "panel":
        pw = int(width * rng.uniform(0.25, 0.6)) if aspect > 1.2 else int(width * rng.uniform(0.6, 0.95))
        ph = int(height * rng.uniform(0.4, 0.75))
        x0 = int(rng.integers(0, width - pw + 1))
        y0 = int(height * rng.uniform(0.05, 0.95) * (1 - ph / height))
        img[y0 : y0 + ph, x0 : x0 + pw] = photo_crop(rng, pw / ph, ph)[:, :pw]
    else:
        b0, b1 = int(height * rng.uniform(0.15, 0.35)), int(height * rng.uniform(0.6, 0.85))
        img[b0:b1] = photo_crop(rng, width / (b1 - b0), b1 - b0)[:, :width]
        img[:b0] = np.clip(rng.uniform(0, 255, 3), 0, 255).astype(np.uint8)
    light = float(np.mean(paper)) > 128
    ink = rng.uniform(0, 70, 3) if light else rng.uniform(190, 255, 3)
    ink_t = tuple(int(x) for x in ink)
    # title band with the brand name, centred on a random point around the label
    band_col = tuple(int(x) for x in rng.uniform(0, 255, 3))
    ty = int(height * rng.uniform(0.12, 0.45))
    th = int(height * rng.uniform(0.14, 0.26))
    if rng.random() < 0.7:
        cv2.rectangle(img, (0, ty), (width - 1, ty + th), band_col, -1)
    text = _brand(rng)
    font = [
        cv2.FONT_HERSHEY_DUPLEX,
        cv2.FONT_HERSHEY_TRIPLEX,
        cv2.FONT_HERSHEY_COMPLEX,
        cv2.FONT_HERSHEY_SIMPLEX,
    ][rng.integers(4)]
    (tw, tht), _ = cv2.getTextSize(text, font, 1.0, 2)
    scale = min(0.8 * th / max(tht, 1), 0.45 * width / max(tw, 1))
    cx = int(rng.uniform(0.3, 0.7) * width)
    bright = float(np.mean(band_col)) > 128
    title_col = (20, 20, 20) if bright else (240, 240, 240)
    org = (int(cx - tw * scale / 2), int(ty + th / 2 + tht * scale / 2))
    cv2.putText(img, text, org, font, scale, title_col, max(1, round(2 * scale)), cv2.LINE_AA)
    # fine print: a few lines of small text below the title
    y = ty + th + int(height * 0.08)
    small = max(0.25, height / 480)
    for _ in range(int(rng.integers(1, 4))):
        if y > height - 4:
            break
        line = " ".join(_brand(rng).lower() for _ in range(int(rng.integers(2, 5))))
        cv2.putText(
            img, line, (int(cx - width * 0.2), y), cv2.FONT_HERSHEY_SIMPLEX, small, ink_t, 1, cv2.LINE_AA
        )
        y += int(height * 0.07)
    # rules at the label's edges
    if rng.random() < 0.6:
        rule = max(1, int(height * rng.uniform(0.02, 0.05)))
        img[:rule] = band_col
        img[-rule:] = band_col
    return img
