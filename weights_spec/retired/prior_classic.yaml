# RETIRED: shipped until the weights trained on the wide library replaced it (weights_spec/*_default.yaml).
# Its file is no longer in the package; the figures below describe it as it was. The classic files are
# reproducible with the recipe below.
# The shipped shape/appearance prior (issue 4). Regenerate with the recipe.command below.
name: prior_classic
file: src/shapo_cli/data/prior_default.pt
sha256: 58404c49e74b08161df23781c561cae255879f1b09e3aa9360fa2570118ff890
size_bytes: 985855
format: shapo-prior
format_version: 1
architecture:
  sdf:
    width: 192
    depth: 4
    skip: []
    pe_octaves: 5
    activation: relu
    latent_dim: 64
  texture:
    width: 128
    depth: 3
    omega0_first: 30.0
    omega0_hidden: 30.0
    code_scale: 4.0
    latent_dim: 64
  codes:
    z_sdf: 64
    z_tex: 64
    instances: 300
recipe:
  command: shapo fit-prior --synth 50 --held-out 3 --out src/shapo_cli/data/prior_default.pt
  preset: default
  train:
    sdf_steps: 6000
    instances_per_batch: 16
    points_per_instance: 1024
    lr_net: 0.001
    lr_codes: 0.002
    lr_decay_at:
    - 0.5
    - 0.8
    clamp_delta: 0.1
    code_init_std: 0.02
    code_reg: 0.0001
    contrastive_weight: 0.1
    margin_pos: 0.5
    margin_neg: 0.0
    tex_steps: 6000
    tex_points_per_instance: 512
    lr_tex_net: 0.001
    lr_tex_codes: 0.002
    tex_surface_jitter: 0.004
    bf16: true             # as trained (bfloat16 SDF on an AMX CPU); the setting is now --precision bf16
    threads: 1
    checkpoint_every: 500
    seed: 0
  sampling:
    n_near_coarse: 7000
    n_near_fine: 7000
    n_uniform: 2000
    sigma_coarse: 0.025
    sigma_fine: 0.005
    n_surface: 8000
    sign_votes: 3
    max_sign_disagreement: 0.02
  latent_fit:            # later: steps raised (the file was re-saved with this block; networks and codes untouched)
    iterations: 200
    lr: 0.015              # shape code (was 0.001: unconverged in 200 steps, held-out PSNR 20.2 dB)
    lr_texture: 0.05       # appearance code
    lr_final_factor: 0.05  # both decay geometrically to 5 % over the iterations
    shape_weight: 1.0
    texture_weight: 0.3
    points_per_iteration: 256
    code_reg: 0.0
    texture_updates_shape: false
    threads: 1
  git_commit: 7fbc594 (the prior code as trained; the run used its working tree at 08:19 UTC)
  torch: 2.13.0+cpu
data:
  source: procedural object library (shapo_cli.synth.shapes.generate_object)
  synth_code_hash: 8d3bd02cc2dfd131   # sample-cache key of the synth code at training (a later byte-identical refactor changed the key, not the objects)
  object_library_check: generate_object over 6 categories x seeds (0, 7, 2000001), sha256 of vertices/faces/colours = baed0d12d3c20ab8 at the training-era commit 9b921cf and again when latent_fit was raised
  object_library_digests: tests/data/object_digests.json (per-object sha256 of vertices/faces/colours, 6 categories x seeds
    0, 7, 2000001; checked in the default suite) with requirements.lock (manifold3d 3.5.4). Under manifold3d 4.0.0 the
    camera, laptop and mug objects differ (camera seed 0 has 1,943 vertices instead of the training-era 5,109).
  synth_code_commit: f47cd1e (last change to synth/shapes and synth/textures.py before training)
  categories:
  - bottle
  - bowl
  - camera
  - can
  - laptop
  - mug
  train_split: train
  train_seeds_per_category: 0..49 (50 seeds)
  held_out_split: test
  held_out_seeds_per_category: 2000000..2000002 (3 seeds)
  benchmark_seeds_per_category: test split, first 5 per category
training_time:
  wall_minutes_total: 24.9
  sampling_seconds: 58.8
  sdf_seconds: 676.0
  texture_seconds: 656.0
  machine: 2 vCPU laptop-class VM shared with other jobs (load average ~5-10 during training)
  cpu_seconds: 814.7
  note: wall time on a 2-vCPU VM shared with 4-10 other jobs; cpu_seconds is what the run itself used
final_losses:
  sdf:
    sdf: 0.0013883909040608377
    code_reg: 9.412902124870723e-05
    contrastive: 4.816093223902893e-07
  texture:
    rgb: 0.010899793164434197
    code_reg: 5.937398183542108e-05
quality:
  fit_prior_report:
    train:
      bottle:
        cd: 0.0002440280074643934
        psnr: 25.270954746303126
        n: 5
      bowl:
        cd: 0.000371220831162396
        psnr: 26.735013204558676
        n: 5
      camera:
        cd: 0.00043653771183994563
        psnr: 19.797426602387425
        n: 5
      can:
        cd: 0.0004444554349301869
        psnr: 22.38068376137673
        n: 5
      laptop:
        cd: 0.0007021097817419644
        psnr: 17.51038230960277
        n: 5
      mug:
        cd: 0.0005729123566832838
        psnr: 24.054810192597273
        n: 5
      mean:
        cd: 0.0004618773539703616
        psnr: 22.624878469471003
    held_out:
      bottle:
        cd: 0.0003174113989310385
        psnr: 22.554093125723398
        cd_mean_code: 0.0025068933272260514
        psnr_mean_code: 11.910281120645449
        fit_seconds: 1.4036799466663676
        n: 3
      bowl:
        cd: 0.0003578755247476293
        psnr: 18.93818396096455
        cd_mean_code: 0.0006673983971955663
        psnr_mean_code: 7.7171866042679005
        fit_seconds: 1.3446711343331117
        n: 3
      camera:
        cd: 0.0006728068310644194
        psnr: 16.43731858494024
        cd_mean_code: 0.0037717366393998537
        psnr_mean_code: 8.98345992423995
        fit_seconds: 1.3705313260000669
        n: 3
      can:
        cd: 0.0004109019378272869
        psnr: 18.37361943272281
        cd_mean_code: 0.0032463295286217354
        psnr_mean_code: 11.899432185834344
        fit_seconds: 1.4170740256662004
        n: 3
      laptop:
        cd: 0.0003864526567514872
        psnr: 21.997008994288322
        cd_mean_code: 0.0014532554269146697
        psnr_mean_code: 13.667539663442554
        fit_seconds: 1.494722751333332
        n: 3
      mug:
        cd: 0.0005503341311164341
        psnr: 23.100879936656497
        cd_mean_code: 0.0010631542112585991
        psnr_mean_code: 7.050183915605676
        fit_seconds: 1.3445778866665326
        n: 3
      mean:
        cd: 0.0004492970800730493
        psnr: 20.233517339215968
        cd_mean_code: 0.0021181279217694126
        psnr_mean_code: 10.204680569005978
        fit_seconds: 1.3958761784442686
    resolution: 64
  benchmark:               # with latent_fit above; python benchmarks/bench_prior.py (load average 5.9)
    seeds: test split, first 5 per category
    points_per_iteration: 256
    cd_x1e-2: 0.047
    cd_mean_code_x1e-2: 0.2104
    psnr_db: 22.29
    psnr_mean_code_db: 10.04
    fit_seconds_cpu: 0.911
    fit_seconds_wall_at_load_5.9: 2.202
    per_category_cd_x1e-2: {bottle: 0.0378, bowl: 0.0374, camera: 0.0724, can: 0.0433, laptop: 0.0344, mug: 0.0588}
    per_category_psnr_db: {bottle: 24.22, bowl: 24.75, camera: 18.17, can: 19.25, laptop: 22.13, mug: 25.22}
    previous_protocol: {lr: 0.001, points_per_iteration: 384, cd_x1e-2: 0.046, psnr_db: 20.18, fit_seconds_cpu: 0.90}
  benchmark_command: python benchmarks/bench_prior.py
goals:  # issue 4's benchmark goals on a 2-core machine
  train_minutes_le_30: {measured: 24.9, met: true}
  held_out_cd_x1e-2_le_0.15: {measured: 0.047, met: true}
  held_out_psnr_db_ge_22: {measured: 22.29, met: true}
  latent_fit_seconds_le_1: {measured_wall: 0.707, measured_cpu: 0.674, met: true, note: "python benchmarks/bench_prior.py --timing-only, 30 objects, load 2.7"}
rejected_variants:
  - what: texture field width 160, 9000 texture steps (same SDF phase, bit-identical SDF losses)
    fit_prior_report: {train_psnr_db: 20.9, held_out_psnr_db: 18.4, wall_minutes: 29.6}
    why_rejected: worse on both than the shipped width 128 x 6000 steps (22.6 / 20.2 dB)
