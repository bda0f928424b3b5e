# Shipped single-shot detector (issue 6). Recipe: the data.* commands, then training.command; scored by metrics_map_percent.test_command.
name: detector_default
file: src/shapo_cli/data/detector_default.pt
sha256: 21515ead79dc4b457efe706a9a6cc34cf41e8133c33fade3beb30b3042be305d
size_bytes: 8443797
architecture:
  preset: default
  model:
    width: 32
    blocks:
    - 1
    - 1
    - 2
    - 1
    fpn_channels: 64
    head_channels: 64
    latent_dim: 64
    num_classes: 6
    max_depth: 4.0
  parameters: 2101432
  input:
  - 320
  - 240
  focal_px: 295.50625
  output_stride: 8
  rotation: 'targets.rotation_frame: allocentric (9-D rotation relative to the viewing ray through the object centre, turned
    back to the camera frame at decoding); loss.rot: 2.0'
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
  note: the session-2 data (/work/detdata/d2 on the training machine), reused unchanged in session 3; it was rendered while
    the synth speed-up (commits 28b793d..2afc99c) was being written, so each chunk came from the synth code in the tree when
    it started. Ground truth is computed identically by both; rerunning the commands with today's synth gives the same distribution,
    not the same pixels.
  val: shapo synth --out DATA/val --split val --frames 120 --seed 12 --instances-per-category 16 --depth-noise kinect -j 2
    --no-contact-sheet
  test: shapo synth --out DATA/test --split test --frames 240 --seed 13 --instances-per-category 16 --depth-noise kinect -j
    2 --no-contact-sheet
training:
  command: python -m torch.distributed.run --standalone --nproc_per_node 2 $(which shapo) train --data DATA/train --val DATA/val
    --out RUN --epochs 40 --time-budget 80 --threads 1
  machine: 2-core CPU, shared with other jobs (torchrun, 2 processes x 1 thread)
  minutes: 77.7
  steps: 14400
  epochs: 36
  train_images_per_second: 26.67
  stopped_early: false
  weights: RUN/detector.pt (the best validation epoch, 34) copied to src/shapo_cli/data/detector_default.pt
  git_commit: 3c66f7c (detector code unchanged since)
  torch: 2.13.0+cpu
metrics_map_percent:
  val_best_epoch:
    iou25: 94.3
    iou50: 93.4
    5deg5cm: 52.6
    5deg10cm: 53.7
    10deg5cm: 65.9
    10deg10cm: 68.5
    mean_iou50_10deg10cm: 80.9
  test:
    iou25: 90.4
    iou50: 87.1
    5deg5cm: 51.2
    5deg10cm: 52.0
    10deg5cm: 66.6
    10deg10cm: 67.8
  test_frames: 240
  note: NOCS benchmark (spd flavour), single-shot (before optimize); synth test split = unseen instances
  test_command: python benchmarks/bench_detect.py --weights src/shapo_cli/data/detector_default.pt --test DATA/test --threads
    2
  test_per_class:
    bottle:
      found_percent: 95.2
      median_deg: 1.7
      median_cm: 0.79
    bowl:
      found_percent: 90.9
      median_deg: 1.6
      median_cm: 0.79
    camera:
      found_percent: 85.8
      median_deg: 11.4
      median_cm: 0.99
    can:
      found_percent: 87.0
      median_deg: 1.4
      median_cm: 0.59
    laptop:
      found_percent: 86.2
      median_deg: 5.2
      median_cm: 1.51
    mug:
      found_percent: 89.8
      median_deg: 13.4
      median_cm: 0.97
speed:
  inference_ms_per_640x480_frame: 40
  inference_note: 'benchmarks/bench_detect.py --weights ... --test DATA/test --threads 2 at load 2.5: 40 ms wall, 80 CPU-ms
    (session 2, same architecture, 1 thread: 37 ms); shapo infer uses 1 thread by default'
  train_images_per_second_torchrun_2x1: 26.67
goals:
  centersnap_camera25_iou50_92.3:
    measured_test: 87.1
    met: false
  centersnap_camera25_10deg10cm_87.9:
    measured_test: 67.8
    met: false
  training_minutes_le_90:
    measured: 77.7
    met: true
  size_mb_le_20:
    measured: 8.44
    met: true
