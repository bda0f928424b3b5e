# shapo optimize: the default ("hybrid") preset, every key with its meaning (refine/config.py RefineConfig).
# Precedence: CLI options > this kind of YAML file (--config) > the preset (--preset) > dataclass defaults.

mode: hybrid              # fast: SDF at observed points + free space | paper: octree + Chamfer | hybrid: both
iterations: 60            # iteration budget per frame of the main run (the paper: 200; preset fast: 150)
min_iterations: 30        # no early stop before this
patience: 12              # stop an object when its best smoothed loss has not improved for this many iterations
rel_tol: 0.002            # ... by more than this fraction of itself
abs_tol: 1.0e-06          # ... plus this absolute amount (a loss near 0 keeps improving relatively forever)
ema: 0.8                  # smoothing of the loss used for the best iterate, early stop and divergence
optimize: [z_sdf, z_tex, rotation, translation, scale]   # parameter groups that move
fine_tune_texture: false  # also adapt the texture network's weights (the paper's appendix B)
finish_iterations: 200    # then this many fast-mode iterations on pose, scale and shape from the main run's best
                          # iterate, no early stop (0: none; presets fast, infer, paper: 0). The Chamfer's sampling
                          # floor and the shape prior hold a hybrid run at "thinner and nearer the camera"
finish_w_code_sdf: 0.0    # ... with this shape-prior weight (w_code_sdf of the finishing stage)
finish_color_points: 64   # ... and the colour term on this many of the observed points (color_points of that stage)
lr_z_sdf: 0.05            # Adam learning rate of the shape code, in units of the category's code spread
lr_z_tex: 0.2             # ... of the appearance code (same units; preset infer: 0.05). 0.05 -> 0.2: PSNR 9.98 ->
                          # 10.49 dB, geometry unchanged (bench_optimize, 11 objects; recovery, 28 objects)
lr_rotation: 0.03         # ... of the so(3) increment on the initial rotation (radians)
lr_translation: 0.02      # ... of the translation increment, in units of the initial scale
lr_scale: 0.02            # ... of the log scale
lr_texture_net: 1.0e-05   # ... of the texture network's weights (appendix B: 1e-5)
lr_rotation_symmetric: 1.0 # rotation rate factor for bottle, bowl, can (their rotation is only the up axis; preset infer: 0)
lr_rotation_tilt: 1.0     # rate factor for tilting the up axis of camera, laptop, mug (object-frame x, z increments;
                          # preset infer: 0.3)
lr_rotation_box_faces: 1.0  # rate factor for the heading of objects infer turned onto the faces seen in their depth
                          # (extras box_faces: cameras, laptops; preset infer: 0, their heading held)
lr_final_factor: 0.1      # learning rates decay geometrically to this fraction over the budget
confidence_lr: true       # multiply an object's learning rates by its mask confidence (the paper)
min_confidence: 0.1       # ... clipped from below at this
w_surface: 1.0            # weight of Huber(G) at the observed depth points (fast mode)
huber_delta: 0.05         # Huber threshold of that term, canonical units (0: plain squared)
w_free: 1.0               # weight of relu(-min G) along observed free-space rays
w_chamfer: 1.0            # weight of the visibility-aware Chamfer distance (paper, hybrid)
w_color: 0.3              # weight of the colour MSE (the paper: 0.3); moves the appearance only
w_code_sdf: 0.001         # weight of mean u^2, u the whitened shape code (the category Gaussian code prior; preset infer: 0.01)
w_code_tex: 0.0001        # ... of the whitened appearance code
n_surface_points: 256     # observed depth points per object and iteration (a fixed random subset)
color_points: 0           # fast/hybrid colour term on this many of them only (0: all; a cheaper texture pass)
n_free_rays: 64           # free-space rays per object and iteration
free_samples_per_ray: 6   # stratified depths per free-space ray
free_resample_every: 1    # redraw the free-space rays every k iterations (0: never)
free_margin_m: 0.01       # free space ends this far (metres) in front of the measured depth
free_ring: 0.15           # width of the pixel ring around the mask whose rays are free, fraction of the mask size
w_support: 3.0            # weight of relu(-min G) on columns just beneath the supporting plane (0: off); stops an
                          # object seen from above from sinking into its table and growing downwards (scale-height)
n_support_columns: 32     # support columns per object and iteration (redrawn with the free-space rays)
support_ring: 0.5         # the plane is fitted (RANSAC) to the depth of a pixel ring this wide (fraction of mask size)
support_inlier_m: 0.005   # RANSAC inlier distance (metres)
support_max_tilt_deg: 25.0  # no support term when the plane's normal is farther than this from the initial up axis
support_margin_m: 0.003   # columns start this far (metres) beneath the plane (depth noise)
support_depth: 0.1        # ... and reach this far further down, in initial scales
mask_erode_px: 0          # erode the mask (pixels) before taking depth points: mixed edge pixels, bleeding masks (preset infer: 2)
fill_holes: true          # mask pixels without depth (sensor edge holes) get the nearest valid mask depth and serve as
                          # Chamfer model -> observed targets only (else the model's rim shrinks to the valid pixels)
hole_max_px: 4            # ... only holes within this many pixels of a valid mask pixel
n_hole_points: 64         # ... at most this many per object (a fixed subset)
min_valid_pixels: 30      # fewer observed depth points: the object keeps its initial estimate (flagged)
outlier_radius: 1.0       # drop depth points farther than this many initial scales from the initial centre
extractor: octree         # paper/hybrid: octree (Algorithm 1) | dense (ordinary grid baseline)
start_lod: 3              # octree: coarse grid of 2^start_lod cells per axis
end_lod: 5                # octree: finest level (the paper uses 6; Table 4 compares 5/6/7)
occupancy: 1.0            # octree: a cell is kept when |G| < occupancy * cell size
dense_resolution: 60      # dense grid: nodes per axis (Table 4: 40/50/60)
dense_band: 0.03          # dense grid: narrow band |G| < band kept
max_model_points: 512     # paper/hybrid: extracted points per object and iteration, at most
extract_every: 20         # paper/hybrid: rerun the occupancy search every k iterations (reproject in between;
                          # preset infer: 10)
visible_only: true        # paper/hybrid: match only the camera-facing model points (false: the whole object)
whiten_codes: true        # optimize codes in units of the category's code spread (false: raw code units)
diverge_factor: 4.0       # diverged when the smoothed loss exceeds this times max(best, first) ...
diverge_floor: 0.001      # ... and this floor; the object is rolled back to its best iterate
scale_bounds: [0.5, 2.0]  # diverged when the scale leaves these multiples of the initial one
runaway_scale: 1.5        # whole refinement: an end scale outside 1/x..x of the start is rolled back to the start
runaway_shift: 0.5        # ... as is a centre moved more than this fraction of the start scale (flag runaway; .inf: off)
seed: 0                   # point subsets and ray draws
