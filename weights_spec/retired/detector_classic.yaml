# RETIRED: shipped until the weights trained on the wide library replaced it (weights_spec/*_default.yaml).
# Its file is no longer in the package; the figures below describe it as it was. The classic files are
# reproducible with the recipe below.
# Shipped single-shot detector (issue 6). Recipe: the data.* commands, then training.command; scored by metrics_map_percent.test_command.
name: detector_classic
file: src/shapo_cli/data/detector_default.pt
sha256: e2c28e686d1a830c026578770afdc6d97c1ab1ac31cb9905a7b3d401d0fab50d
size_bytes: 9122405
architecture:
  preset: default
  model:
    width: 32
    stem_channels: 32
    blocks:
    - 1
    - 1
    - 2
    - 1
    fpn_channels: 64
    head_channels: 64
    pose_head_channels: 128
    latent_dim: 64
    num_classes: 6
    max_depth: 4.0
  parameters: 2270840
  input:
  - 320
  - 240
  focal_px: 295.50625
  output_stride: 8
  rotation: 'targets.rotation_frame: allocentric (9-D rotation relative to the viewing ray through the object centre, turned
    back to the camera frame at decoding); loss.rot: 2.0'
  stem_and_pose_head: 'model.stem_channels 32 per stream (colour, depth) and model.pose_head_channels 128 (the previous detector:
    16 and 64)'
prior: src/shapo_cli/data/prior_default.pt (instance codes of the synth train pool)
data:
  train: shapo synth --out DATA/train/sSEED --split train --frames 800 --seed SEED --instances-per-category 16 --depth-noise
    kinect -j 2 --no-contact-sheet  (SEED = the chunks listed)
  train_chunks:
  - s11
  - s14
  - s15
  - s16
  train_chunk_frames: 800
  note: the data rendered for the first (camera-frame) detector (/work/detdata/d2 on the training machine), reused unchanged by the two after it; it was rendered
    while the synth speed-up (commits 28b793d..2afc99c) was being written, so each chunk came from the synth code in the tree
    when it started. Ground truth is computed identically by both; rerunning the commands with today's synth gives the same
    distribution, not the same pixels.
  val: shapo synth --out DATA/val --split val --frames 120 --seed 12 --instances-per-category 16 --depth-noise kinect -j 2
    --no-contact-sheet
  test: shapo synth --out DATA/test --split test --frames 240 --seed 13 --instances-per-category 16 --depth-noise kinect -j
    2 --no-contact-sheet
training:
  command: python -m torch.distributed.run --standalone --nproc_per_node 2 $(which shapo) train --data DATA/train --val DATA/val
    --out RUN --epochs 40 --time-budget 80 --threads 1
  per_process_command: shapo train --data DATA/train --val DATA/val --out RUN --epochs 40 --time-budget 80 --threads 1
  machine: 2-core CPU, shared with other jobs (torchrun, 2 processes x 1 thread)
  minutes: 81.0
  steps: 12400
  epochs: 31
  train_images_per_second: 21.97
  stopped_early: false
  weights: RUN/detector.pt (the best validation epoch, 29) copied to src/shapo_cli/data/detector_default.pt, then (later)
    re-exported with decode.min_distance 1 instead of the 2 it was trained and validated with (same tensors)
  git_commit: f27f8f6
  torch: 2.13.0+cpu
  reexport_command: 'python -c "import dataclasses as d, torch; from shapo_cli.detect.weights import load_detector, export_weights;
    p=''src/shapo_cli/data/detector_default.pt''; m,c=load_detector(p); meta=torch.load(p, weights_only=True)[''meta'']; export_weights(p,
    m, d.replace(c, decode=d.replace(c.decode, min_distance=1)), {**meta, ''decode_min_distance_trained_with'': 2})"'
  reexport_note: today's DecodeConfig default is min_distance 1, so rerunning training.command gives that decoding directly;
    on 80 val frames (shapo infer, refined) IoU25 / IoU50 93.6 / 91.3 -> 95.5 / 92.9, 5deg10cm 85.6 -> 85.4, 10deg10cm 92.2
    -> 91.5
metrics_map_percent:
  val_best_epoch:
    iou25: 93.8
    iou50: 92.2
    5deg5cm: 55.1
    5deg10cm: 56.8
    10deg5cm: 70.5
    10deg10cm: 72.9
    mean_iou50_10deg10cm: 82.6
  test:
    iou25: 95.0
    iou50: 92.4
    5deg5cm: 54.3
    5deg10cm: 55.3
    10deg5cm: 69.1
    10deg10cm: 70.4
  test_frames: 240
  note: NOCS benchmark (spd flavour), single-shot (before optimize); synth test split = unseen instances
  test_command: python benchmarks/bench_detect.py --weights src/shapo_cli/data/detector_default.pt --test DATA/test --threads
    2
  test_per_class:
    bottle:
      found_percent: 99.4
      median_deg: 1.7
      median_cm: 0.76
    bowl:
      found_percent: 92.0
      median_deg: 1.6
      median_cm: 0.67
    camera:
      found_percent: 89.9
      median_deg: 10.1
      median_cm: 1.0
    can:
      found_percent: 94.8
      median_deg: 1.7
      median_cm: 0.64
    laptop:
      found_percent: 89.4
      median_deg: 4.7
      median_cm: 1.38
    mug:
      found_percent: 91.3
      median_deg: 13.1
      median_cm: 0.91
  val_best_epoch_note: validation during training decoded with min_distance 2
  test_with_scene_priors:
    # what shapo infer --no-refine returns with box faces and 3-point handles: the network's single forward pass, then three closed-form
    # geometric corrections read off the same frame's depth (no optimisation, no prior network; see docs/design.md, scene priors)
    iou25: 95.0
    iou50: 93.0
    5deg5cm: 83.9
    5deg10cm: 85.5
    10deg5cm: 86.5
    10deg10cm: 88.2
  test_with_scene_priors_stages:
    # 10deg10cm mAP after each correction, in the order infer applies them; per class: bottle bowl camera can laptop mug
    network_only: {10deg10cm: 70.4, per_class: [99.4, 98.4, 26.1, 97.8, 80.0, 20.8]}
    upright_prior_plane: {10deg10cm: 72.4, per_class: [99.4, 98.4, 30.6, 97.8, 83.7, 24.4]}
    box_faces_cameras_laptops: {10deg10cm: 81.2, per_class: [99.4, 98.4, 74.5, 97.8, 93.0, 24.4]}
    mug_handles_min_points_3: {10deg10cm: 88.2, per_class: [99.4, 98.4, 74.5, 97.8, 93.0, 66.1]}
  test_with_scene_priors_note: 'benchmarks/bench_detect.py prints the stages (the run at commit 7a1a0a7); the
    detector runs in bf16, and its pose columns move by 0.1-0.2 between runs (an earlier run: 86.7 / 88.3, laptops 93.9).
    Before the box faces, infer applied the upright prior and mug handles found from >= 15 points only: 95.0 / 92.7 / 66.3 / 67.5
    / 75.4 / 76.9. Settings chosen on the 120 val frames (network 79.1 -> 86.2 with box faces on cameras; mug handles from
    >= 3 points 51 -> 74 mug AP there)'
speed:
  inference_ms_per_640x480_frame: 42
  scene_priors_ms_per_640x480_frame: 25
  inference_note: 'benchmarks/bench_detect.py --weights ... --test DATA/test --threads 2 at load 0.6: 42 ms wall, 82 CPU-ms
    for the network and decoding, + 25 ms for the scene priors (upright plane fit, box faces, mug handles) = 67 ms (an earlier
    run: 71 ms for the network at load 2.0); shapo infer uses 1 thread by default'
  train_images_per_second_torchrun_2x1: 21.97
goals:
  centersnap_camera25_iou50_92.3:
    measured_test: 92.4
    met: true
  centersnap_camera25_10deg10cm_87.9:
    measured_test: 70.4
    measured_test_with_scene_priors: 88.2
    met: 'with the scene priors that shapo infer applies (88.2); the network alone: no (70.4)'
  training_minutes_le_90:
    measured: 81.0
    met: true
  size_mb_le_20:
    measured: 9.12
    met: true
