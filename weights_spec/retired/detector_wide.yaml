# RETIRED: shipped until the same network fine-tuned with left-right flips, decoded with flip averaging, replaced it
# (weights_spec/detector_default.yaml). Its file is no longer in the package (the new one's init: sha256 below);
# the figures below describe it as it was.
# The shipped single-shot detector: the classic detector fine-tuned on the `wide` object library with the wide
# prior's codes. Recipe: the data.* commands, then training.command (or scripts/train_weights.sh with the
# variables in training.script). The detector shipped before it: weights_spec/retired/detector_classic.yaml.
name: detector_wide
file: src/shapo_cli/data/detector_default.pt
sha256: 93e8e5e439f73912042405eed5cabb1987362b2e35f378fcf2d603f40a7c5bc2
size_bytes: 9121429
architecture:            # unchanged from the classic detector (its weights are the starting point)
  preset: default
  model: {width: 32, stem_channels: 32, blocks: [1, 1, 2, 1], fpn_channels: 64, head_channels: 64,
          pose_head_channels: 128, latent_dim: 64, num_classes: 6, max_depth: 4.0}
  parameters: 2270840
  input: [320, 240]
  output_stride: 8
  rotation: allocentric (targets.rotation_frame); decode.min_distance 1
prior: src/shapo_cli/data/prior_default.pt (weights_spec/prior_default.yaml; the wide prior's train-pool codes)
init: the classic detector, sha256 e2c28e686d1a830c026578770afdc6d97c1ab1ac31cb9905a7b3d401d0fab50d
  (weights_spec/retired/detector_classic.yaml)
data:
  train: shapo synth --out runs/wide/data/train/sSEED --split train --frames 800 --seed SEED --instances-per-category 16
    --depth-noise kinect --library wide -j 1 --no-contact-sheet  (SEED = 11, 14, 15, 16; 3200 frames)
  val: shapo synth --out runs/wide/data/val --split val --frames 120 --seed 12 --instances-per-category 16 --depth-noise
    kinect --library wide -j 1 --no-contact-sheet
  test: shapo synth --out runs/wide/data/test --split test --frames 240 --seed 13 --instances-per-category 16
    --depth-noise kinect --library wide -j 1 --no-contact-sheet
training:
  command: python -m torch.distributed.run --standalone --nproc_per_node 2 $(which shapo) train --data runs/wide/data/train
    --val runs/wide/data/val --prior runs/wide/prior.pt --out runs/wide/detector_ft --epochs 15 --time-budget 60
    --threads 1 --init src/shapo_cli/data/detector_default.pt --lr 3e-4
  script: DET=runs/wide/detector_ft INIT=src/shapo_cli/data/detector_default.pt EPOCHS=15 BUDGET=60 LR=3e-4 NICE=2
    scripts/train_weights.sh wide runs/wide   (INIT = the classic detector, before this file replaced it)
  then: cp runs/wide/detector_ft/detector.pt src/shapo_cli/data/detector_default.pt
  machine: AMD EPYC, 2 cores (AVX2), fp32, torchrun 2 processes x 1 thread
  minutes: 55.6
  steps: 4400
  epochs: 11           # the 60-minute budget fitted 11 of the 15 planned epochs (and the lr schedule to them)
  best_epoch: 9
  train_images_per_second: 11.68
  stopped_early: false
  note: validation was still rising at the end (epochs 7-10 mean_iou50_10deg10cm 75.7, 74.5, 77.8, 77.7); a longer
    fine-tune is the obvious next step
  git_commit: 1151360
  torch: 2.13.0+cpu
metrics_map_percent:
  val_per_epoch_mean_iou50_10deg10cm: [66.0, 69.7, 70.8, 71.7, 71.1, 74.2, 74.1, 75.7, 74.5, 77.8, 77.7]
  val_best_epoch:      # the network alone (no scene priors), wide validation split, 120 frames
    iou25: 88.1
    iou50: 85.1
    5deg5cm: 51.4
    5deg10cm: 52.6
    10deg5cm: 68.0
    10deg10cm: 70.4
  # shapo infer (scene priors, refined with the infer preset), python benchmarks/bench_infer.py --skip-speed
  # --test T --frames N --workers 2 [--workers 1 for the classic rows], AMD EPYC 2 cores, fp32; mAP %, single-shot /
  # refined; "mean*" = over the classes with ground truth. The classic detector + prior on the same frames beside it.
  # "refined" rows: the infer preset as these weights shipped; "single_shot_now" / "refined_now": the current infer
  # defaults (the mug handle searched beside the mask; quarter-turn headings, half-turn and seen-heading rivals,
  # per-object draws, the detector's size, its scale held; docs/benchmarks.md, "Seen-heading rivals and
  # per-object draws").
  infer_test_classic_library:   # shapo synth --out data/test --split test --frames 240 --seed 13 --instances-per-category 16 --depth-noise kinect
    frames: 240
    columns: [iou25, iou50, 5deg5cm, 5deg10cm, 10deg5cm, 10deg10cm]
    single_shot: [94.0, 91.1, 83.5, 85.7, 87.4, 89.6]
    refined: [93.9, 91.1, 85.9, 86.5, 89.4, 90.0]
    single_shot_now: [94.0, 91.2, 85.2, 87.5, 88.1, 90.4]
    refined_now: [93.9, 92.0, 91.0, 91.8, 93.9, 94.8]
    classic_weights_refined: [94.7, 92.5, 88.5, 89.2, 91.5, 92.2]
    per_class_refined_10deg10cm: {bottle: 100.0, bowl: 99.2, camera: 68.1, can: 98.6, laptop: 86.8, mug: 87.4}
    classic_weights_per_class_refined_10deg10cm: {bottle: 99.4, bowl: 98.5, camera: 79.9, can: 99.4, laptop: 90.3, mug: 85.8}
  infer_test_wide_library:      # the data.test command above, 240 frames
    frames: 240
    columns: [iou25, iou50, 5deg5cm, 5deg10cm, 10deg5cm, 10deg10cm]
    single_shot: [87.6, 84.2, 78.1, 81.0, 81.5, 84.4]
    refined: [87.6, 85.6, 80.1, 81.9, 83.3, 85.4]
    single_shot_now: [87.5, 84.5, 81.2, 84.1, 83.8, 86.7]
    refined_now: [87.5, 85.1, 86.3, 87.8, 89.4, 90.9]
    first_80_frames_refined: [88.6, 84.3, 75.8, 77.3, 80.7, 82.8]
    classic_weights_first_80_frames_refined: [74.1, 67.4, 69.1, 74.4, 74.6, 80.0]
  infer_real_meshes:            # docs/real_meshes.md: 40 frames from 15 real meshes, bottle bowl can laptop mug
    frames: 40
    columns: [iou25, iou50, iou75, 5deg5cm, 5deg10cm, 10deg5cm, 10deg10cm]
    single_shot_mean_present: [85.9, 83.9, 74.4, 82.3, 87.2, 88.1, 93.2]
    refined_mean_present: [86.6, 85.9, 73.6, 84.5, 87.7, 90.5, 93.5]
    single_shot_now_mean_present: [85.9, 83.9, 75.7, 84.0, 89.0, 90.0, 95.1]
    refined_now_mean_present: [86.6, 85.9, 79.3, 89.0, 91.8, 93.4, 96.0]
    classic_weights_single_shot_mean_present: [77.7, 73.8, 61.8, 77.6, 84.9, 82.1, 89.6]
    classic_weights_refined_mean_present: [77.7, 74.3, 66.5, 83.5, 85.4, 88.3, 90.2]
    found_percent_single_shot: {bottle: 89.1, bowl: 84.1, can: 76.9, laptop: 77.8, mug: 91.7}
    classic_weights_found_percent_single_shot: {bottle: 90.6, bowl: 84.1, can: 56.4, laptop: 77.8, mug: 83.3}
speed:
  note: the architecture is the classic detector's, so the speed figures of README.md and docs/benchmarks.md hold
goals:
  size_mb_le_20: {measured: 9.12, met: true}
  training_minutes_le_90: {measured: 55.6, met: true}
