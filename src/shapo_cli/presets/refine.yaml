# shapo optimize: the default ("hybrid") preset, every key with its meaning.
# Precedence: CLI options > a YAML file like this one (--config, infer --refine-config) > the preset (--preset) >
# the defaults. A file may give any subset, in these sections; the flat names of older files (iterations: 40,
# lr_z_sdf: 0.1, w_support: 0) are still read. Why the presets differ: docs/experiments.md.

mode: hybrid              # fast: SDF at observed points + free space | paper: octree + Chamfer | hybrid: both
optimize: [z_sdf, z_tex, rotation, translation, scale]   # parameter groups that move
fine_tune_texture: false  # also adapt the texture network's weights (the paper's appendix B)
whiten_codes: true        # optimize codes in units of the category's code spread (false: raw code units)
size_from: shape          # a refined object's size: its refined shape's tight box (shape) | its start's extents
                          # (size / scale, a detection's size head) times the refined scale (detector; preset infer)
seed: 0                   # point subsets and ray draws

schedule:                 # the main run
  iterations: 60          # iteration budget per frame (the paper: 200; presets fast: 150, infer: 40)
  min_iterations: 30      # no early stop before this
  patience: 12            # stop an object when its best smoothed loss has not improved for this many iterations
  rel_tol: 0.002          # ... by more than this fraction of itself
  abs_tol: 1.0e-06        # ... plus this absolute amount (a loss near 0 keeps improving relatively forever)
  ema: 0.8                # smoothing of the loss used for the best iterate, early stop and divergence

lr:                       # Adam learning rates (flat names: lr_z_sdf, ...)
  z_sdf: 0.05             # shape code, in units of the category's code spread
  z_tex: 0.2              # appearance code, same units (preset infer: 0.05)
  rotation: 0.03          # so(3) increment on the initial rotation (radians)
  translation: 0.02       # translation increment, in units of the initial scale
  scale: 0.02             # log scale (preset infer: 0, the detector's scale held)
  texture_net: 1.0e-05    # texture network's weights, with fine_tune_texture (appendix B: 1e-5)
  rotation_symmetric: 1.0 # rotation rate factor for bottle, bowl, can (their rotation is only the up axis; infer: 0)
  rotation_tilt: 1.0      # rate factor for tilting the up axis of camera, laptop, mug (object-frame x, z; infer: 0.3)
  rotation_seen_heading: 1.0  # rate factor for the heading of objects whose heading infer read off their depth:
                          # cameras, laptops turned onto their seen faces, mugs to their seen handle (infer: 0, held)
  final_factor: 0.1       # the rates decay geometrically to this fraction over the budget
  confidence_lr: true     # multiply an object's rates by its mask confidence (the paper)
  min_confidence: 0.1     # ... clipped from below at this

weights:                  # loss weights (flat names: w_surface, ...; huber_delta)
  surface: 1.0            # Huber(G) at the observed depth points (fast, hybrid)
  huber_delta: 0.05       # Huber threshold of that term, canonical units (0: plain squared)
  free: 1.0               # relu(-min G) along observed free-space rays
  support: 3.0            # relu(-min G) on columns just beneath the supporting plane (0: off): an object seen from
                          # above must not sink into its table and grow downwards
  chamfer: 1.0            # visibility-aware Chamfer distance (paper, hybrid)
  color: 0.3              # colour MSE (the paper: 0.3); moves the appearance only
  code_sdf: 0.001         # mean u^2, u the whitened shape code: the category's Gaussian code prior (infer: 0.01)
  code_tex: 0.0001        # ... of the whitened appearance code

observe:                  # which observed points enter
  n_surface_points: 256   # observed depth points per object and iteration (a fixed random subset)
  color_points: 0         # fast/hybrid colour term on this many of them only (0: all; a cheaper texture pass)
  mask_erode_px: 0        # erode the mask (pixels) before taking depth points: mixed edge pixels (preset infer: 2)
  fill_holes: true        # mask pixels without depth (sensor edge holes) get the nearest valid mask depth and serve as
                          # Chamfer model -> observed targets only (else the model's rim shrinks to the valid pixels)
  hole_max_px: 4          # ... only holes within this many pixels of a valid mask pixel
  n_hole_points: 64       # ... at most this many per object (a fixed subset)
  min_valid_pixels: 30    # fewer observed depth points: the object keeps its initial estimate (flagged)
  outlier_radius: 1.0     # drop depth points farther than this many initial scales from the initial centre

free_space:               # where the object is not: free-space rays, and columns beneath its support
  n_free_rays: 64         # free-space rays per object and iteration
  free_samples_per_ray: 6 # stratified depths per free-space ray (and per support column)
  free_resample_every: 1  # redraw the free-space rays and support columns every k iterations (0: never)
  free_margin_m: 0.01     # free space ends this far (metres) in front of the measured depth
  free_ring: 0.15         # width of the pixel ring around the mask whose rays are free, fraction of the mask size
  n_support_columns: 32   # support columns per object and iteration
  support_ring: 0.5       # the plane is fitted (RANSAC) to the depth of a pixel ring this wide (fraction of mask size)
  support_inlier_m: 0.005 # RANSAC inlier distance (metres)
  support_max_tilt_deg: 25.0  # no support term when the plane's normal is farther than this from the initial up axis
  support_margin_m: 0.003 # columns start this far (metres) beneath the plane (depth noise)
  support_depth: 0.1      # ... and reach this far further down, in initial scales

extract:                  # surface extraction of the paper and hybrid modes
  extractor: octree       # octree (Algorithm 1) | dense (ordinary grid baseline)
  start_lod: 3            # octree: coarse grid of 2^start_lod cells per axis
  end_lod: 5              # octree: finest level (the paper uses 6; Table 4 compares 5/6/7)
  occupancy: 1.0          # octree: a cell is kept when |G| < occupancy * cell size
  dense_resolution: 60    # dense grid: nodes per axis (Table 4: 40/50/60)
  dense_band: 0.03        # dense grid: narrow band |G| < band kept
  max_model_points: 512   # extracted points per object and iteration, at most
  extract_every: 20       # rerun the occupancy search every k iterations, reproject in between (preset infer: 10)
  visible_only: true      # match only the camera-facing model points (false: the whole object)

finish:                   # after the main run (fast, hybrid): fast-mode iterations from its best iterate
  iterations: 200         # on pose, scale and shape, no early stop (0: none; presets fast, infer, paper: 0)
  w_code_sdf: 0.0         # ... with this shape-prior weight (weights.code_sdf of this stage)
  color_points: 64        # ... and the colour term on this many of the observed points (observe.color_points)

guard:                    # robustness
  diverge_factor: 4.0     # diverged when the smoothed loss exceeds this times max(best, first) ...
  diverge_floor: 0.001    # ... and this floor; the object is rolled back to its best iterate
  scale_bounds: [0.5, 2.0]  # diverged when the scale leaves these multiples of the initial one
  runaway_scale: 1.5      # whole refinement: an end scale outside 1/x..x of the start is rolled back to the start
  runaway_shift: 0.5      # ... as is a centre moved more than this fraction of the start scale (flag runaway; .inf: off)
  start_fit: []           # objects of these categories go back to their single-shot estimate where its fit check
                          # (as score: every observed point, score.free_rays rays) is start_fit_margin below the
                          # refined end's (flag start_fit; infer: [laptop]; [] off)
  start_fit_margin: 0.2   # ... this fraction

headings:                 # quarter-turn heading hypotheses before the run (refine/headings.py)
  categories: [camera]    # objects whose detector heading may be a quarter or half turn off (laptops: no gain)
  turns: 4                # headings tried about the up axis, k * 360 / turns (1: off; preset paper: 1)
  margin: 0.3             # turn only when the best score (surface Huber + free space) is this fraction below its own
  rival: true             # also refine each from the half turn of its start (front and back of a camera look alike)
  rival_margin: 0.3       # ... and keep the rival's end when its final surface + free terms are this fraction lower
  turned_rival_margin: 0.0  # ... this margin instead where the test turned the start a half turn: the rival is then
                          # the detector's heading, and the lower terms choose (the test tells a half turn poorly)
  detector_rival: true     # where the test turned the start a quarter turn, also refine from the detector's heading
                          # and its half turn (two more ends; the better of them by rival_margin), and end there ...
  detector_rival_margin: 0.0  # ... when its final surface + free terms are this fraction below the turned end's
  seen_rival: []          # objects of these categories whose heading infer read off their depth (seen faces, seen
                          # handle) are also refined with that heading freed (infer: [laptop, mug]; [] off)
  seen_rival_rate: 0.3    # ... at this factor of the rotation rate (the held end: lr.rotation_seen_heading)
  seen_rival_margin: 0.1  # ... and end freed when its final surface + free terms are this fraction below the held
  seen_blend: []          # ... or, for these of them, end between the held and the freed end (no choice; infer:
                          # [laptop]; [] off)
  seen_blend_weight: 0.5  # ... this fraction of the way from the held end to the freed one (rotation: geodesic)
  rival_judge: terms      # what the margins compare: terms (the ends' final surface + free terms) or fit (their
                          # fit check, as score: every observed point and score.free_rays free-space rays)

score:                    # a refined object's score: how its class's detections rank (the benchmark's AP)
  fit_scale: 0.002        # detection score x exp(-data / fit_scale), data = surface term at every observed point +
                          # free-space term over free_rays of its free-space rays, at the refined pose and code: an
                          # object that ends off its data falls in its class's ranking (0: keep the detection
                          # score, as do objects left at their start). extras.refine.score records the parts
  free_rays: 1024         # free-space rays of that check: an even subset of the object's pool (4096)
