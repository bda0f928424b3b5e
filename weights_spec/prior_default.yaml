# The shipped shape/appearance prior, trained on the `wide` procedural object library. Regenerate with
# recipe.command (or step "prior" of scripts/train_weights.sh wide ROOT), then copy the file to `file`.
# The prior shipped before it (the `classic` library): weights_spec/retired/prior_classic.yaml.
name: prior_default
file: src/shapo_cli/data/prior_default.pt
sha256: 760195679becbd364e84e65c8c9aba70bc64f810d4901bb6d12f6edac4b1ac38
size_bytes: 985967
format: shapo-prior
format_version: 1
architecture:            # the `default` fit-prior preset, unchanged from the classic prior
  sdf: {width: 192, depth: 4, skip: [], pe_octaves: 5, activation: relu, latent_dim: 64}
  texture: {width: 128, depth: 3, omega0_first: 30.0, omega0_hidden: 30.0, code_scale: 4.0, latent_dim: 64}
  codes: {z_sdf: 64, z_tex: 64, instances: 300}
recipe:
  command: shapo fit-prior --synth 50 --held-out 3 --library wide --out runs/wide/prior.pt --threads 1
  then: cp runs/wide/prior.pt src/shapo_cli/data/prior_default.pt
  preset: default        # 6000 SDF steps, 6000 texture steps; the train block of prior_classic.yaml, precision fp32
  precision: fp32        # --precision auto on an AMD EPYC (AVX2, no native bf16)
  git_commit: 1151360 (the tree the run used; the fit-prior and synth code as at 4dda744)
  torch: 2.13.0+cpu
data:
  source: procedural object library `wide` (shapo_cli.synth.shapes, library wide; docs/object_library.md)
  object_library_digests: tests/data/object_digests.json (both libraries; default suite) with requirements.lock
  categories: [bottle, bowl, camera, can, laptop, mug]
  train_seeds_per_category: 0..49 (50 seeds; instance names <category>_w00000NN)
  held_out_split: test
  held_out_seeds_per_category: 2000000..2000002 (3 seeds)
training_time:
  wall_minutes_total: 33.4
  sampling_seconds: 31.4
  sdf_seconds: 1519.8
  texture_seconds: 407.5
  machine: AMD EPYC, 2 cores (AVX2), nice 5, beside a synth/benchmark job on the other core
final_losses:
  sdf: {sdf: 0.001449, code_reg: 9.63e-05, contrastive: 1.96e-07}
  texture: {rgb: 0.01366, code_reg: 6.76e-05}
quality:
  # the fit-prior report (CD x10^-2 in the evaluate convention, PSNR dB; 5 train and 3 held-out objects per category)
  fit_prior_report:
    train:    {cd_x1e-2: {bottle: 0.022, bowl: 0.043, camera: 0.051, can: 0.045, laptop: 0.033, mug: 0.065, mean: 0.043},
               psnr_db: {bottle: 22.5, bowl: 23.6, camera: 19.9, can: 20.7, laptop: 21.5, mug: 19.4, mean: 21.3}}
    held_out: {cd_x1e-2: {bottle: 0.020, bowl: 0.038, camera: 0.062, can: 0.042, laptop: 0.057, mug: 0.061, mean: 0.047},
               psnr_db: {bottle: 18.9, bowl: 32.0, camera: 20.8, can: 15.1, laptop: 20.2, mug: 23.7, mean: 21.8},
               cd_mean_code_x1e-2: 0.211, latent_fit_seconds: 1.11}
  note: the classic prior's held-out figures on classic objects were CD 0.045 / PSNR 20.2 dB (fit-prior report)
