# The shipped single-shot detector: the wide detector (weights_spec/retired/detector_wide.yaml) fine-tuned with
# left-right mirrored frames (`shapo train --flip 0.5`), shipped with flip averaging on (`decode.flip_average`:
# the network also runs on the mirrored frame, the two averaged). Recipe: the data.* commands (those of the wide
# detector), then training.command, then training.then.
name: detector_default
file: src/shapo_cli/data/detector_default.pt
sha256: 351eeb6b73b4bc72bccc339a5aa4b5a748ed980ca3ba41adce700eb1f5deea6a
size_bytes: 9122291
architecture:            # unchanged from the wide detector (its weights are the starting point)
  preset: default
  model: {width: 32, stem_channels: 32, blocks: [1, 1, 2, 1], fpn_channels: 64, head_channels: 64,
          pose_head_channels: 128, latent_dim: 64, num_classes: 6, max_depth: 4.0}
  parameters: 2270840
  input: [320, 240]
  output_stride: 8
  rotation: allocentric (targets.rotation_frame); decode.min_distance 1; decode.flip_average true
prior: src/shapo_cli/data/prior_default.pt (weights_spec/prior_default.yaml; the wide prior's train-pool codes)
init: the wide detector, sha256 93e8e5e439f73912042405eed5cabb1987362b2e35f378fcf2d603f40a7c5bc2
  (weights_spec/retired/detector_wide.yaml)
data:
  train: shapo synth --out runs/wide/data/train/sSEED --split train --frames 800 --seed SEED --instances-per-category 16
    --depth-noise kinect --library wide -j 1 --no-contact-sheet  (SEED = 11, 14, 15, 16; 3200 frames)
  val: shapo synth --out runs/wide/data/val --split val --frames 120 --seed 12 --instances-per-category 16 --depth-noise
    kinect --library wide -j 1 --no-contact-sheet
  test: shapo synth --out runs/wide/data/test --split test --frames 240 --seed 13 --instances-per-category 16
    --depth-noise kinect --library wide -j 1 --no-contact-sheet
training:
  command: python -m torch.distributed.run --standalone --nproc_per_node 2 $(which shapo) train --data runs/wide/data/train
    --val runs/wide/data/val --out runs/flip/detector --epochs 4 --threads 1 --init src/shapo_cli/data/detector_default.pt
    --lr 2e-4 --flip 0.5 --precision fp32
  command_note: --init is the wide detector (before this file replaced it); --prior is left at the shipped prior
  then: python scripts/set_detector_decode.py runs/flip/detector/detector.pt src/shapo_cli/data/detector_default.pt
    flip_average=true
  machine: AMD EPYC, 2 cores (AVX2), fp32, torchrun 2 processes x 1 thread
  minutes: 19.5
  steps: 1600
  epochs: 4
  best_epoch: 3
  train_images_per_second: 13.1
  stopped_early: false
  git_commit: 341fcc6
  torch: 2.13.0+cpu
metrics_map_percent:
  # the network alone (no scene priors, no flip averaging: validation decodes with the training config), wide
  # validation split, 120 frames, mean of IoU50 and 10deg10cm by epoch (the wide detector: 77.8)
  val_per_epoch_mean_iou50_10deg10cm: [75.3, 74.5, 75.7, 77.1]
  val_best_epoch: {iou25: 88.5, iou50: 85.6, 5deg5cm: 53.0, 5deg10cm: 54.4, 10deg5cm: 66.9, 10deg10cm: 68.6}
  # shapo infer (scene priors, refined with the infer preset, flip averaging as shipped), python
  # benchmarks/bench_infer.py --skip-speed --test T --frames N --workers 2 --precision fp32, AMD EPYC 2 cores (AVX2);
  # mAP %, mean over the classes with ground truth; the wide detector's figures (same command) beside them
  columns: [iou25, iou50, iou75, 5deg5cm, 5deg10cm, 10deg5cm, 10deg10cm]
  infer_test_classic_library:   # shapo synth --out data/test --split test --frames 240 --seed 13 --instances-per-category 16 --depth-noise kinect
    frames: 240
    single_shot: [95.0, 92.8, 85.6, 87.6, 89.3, 90.7, 92.5]
    refined: [94.8, 93.2, 88.6, 90.1, 90.6, 93.5, 94.1]
    wide_detector_refined: [93.9, 92.0, 88.2, 91.0, 91.8, 93.9, 94.8]
    per_class_refined_10deg10cm: {bottle: 99.4, bowl: 100.0, camera: 83.1, can: 99.2, laptop: 89.2, mug: 93.7}
  infer_test_wide_library:      # the data.test command above
    frames: 240
    single_shot: [87.7, 84.7, 74.6, 81.6, 83.8, 84.6, 86.9]
    refined: [87.9, 85.5, 80.4, 87.7, 88.7, 90.5, 91.5]
    wide_detector_refined: [87.5, 85.1, 78.6, 86.3, 87.8, 89.4, 90.9]
    wide_detector_with_flip_averaging_refined: [86.8, 83.9, 77.8, 85.4, 86.4, 88.1, 89.4]
    per_class_refined_10deg10cm: {bottle: 95.7, bowl: 96.9, camera: 78.0, can: 98.2, laptop: 97.4, mug: 82.5}
  infer_real_meshes:            # docs/real_meshes.md: 40 frames, bottle bowl can laptop mug
    frames: 40
    single_shot: [90.4, 88.5, 80.0, 88.7, 91.2, 89.4, 91.9]
    refined: [90.9, 89.8, 84.7, 90.5, 91.7, 93.3, 94.7]
    wide_detector_refined: [86.6, 85.9, 79.3, 89.0, 91.8, 93.4, 96.0]
    wide_detector_with_flip_averaging_refined: [91.2, 90.1, 82.6, 92.6, 94.7, 93.2, 95.3]
    found_percent_single_shot: {bottle: 85.9, bowl: 88.6, can: 82.1, laptop: 91.7, mug: 91.7}
    found_percent_refined: {bottle: 85.9, bowl: 93.2, can: 84.6, laptop: 94.4, mug: 91.7}
    wide_detector_found_percent_single_shot: {bottle: 89.1, bowl: 84.1, can: 76.9, laptop: 77.8, mug: 91.7}
speed:
  # python benchmarks/bench_infer.py --speed-only --precisions fp32 --repeats 3 --cold 0 [--detector OLD], one after
  # the other on the same AMD EPYC (AVX2), seconds per frame, the example capture
  detect_s: 0.13
  detect_s_wide_detector: 0.12
  frame_s: 7.05
  frame_s_wide_detector: 6.61
goals:
  size_mb_le_20: {measured: 9.12, met: true}
  training_minutes_le_90: {measured: 19.5, met: true}
