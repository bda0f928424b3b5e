# Shipped single-shot detector (issue 6). Recipe: the data.* commands, then training.command; scored by metrics_map_percent.test_command.
name: detector_default
file: src/shapo_cli/data/detector_default.pt
sha256: dbbb463b126c772bb2c81d7bb92078ed55c0ee7cc3ec67364af56158572a239d
size_bytes: 8443733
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
  note: 'regenerated in session 2 (10:06-10:14 UTC) while the synth speed-up (commits 28b793d..2afc99c) was being
    written: each chunk was rendered by the synth code in the tree when it started (s16, at 10.3 frames/s, at least
    partly by the new texture/noise code). Ground truth is computed identically by both; rerunning the commands
    with today''s synth gives the same distribution, not the same pixels. DATA = /work/detdata/d2 on the training
    machine.'
  val: shapo synth --out DATA/val --split val --frames 120 --seed 12 --instances-per-category 16 --depth-noise kinect
    -j 2 --no-contact-sheet
  test: shapo synth --out DATA/test --split test --frames 240 --seed 13 --instances-per-category 16 --depth-noise
    kinect -j 2 --no-contact-sheet
training:
  command: python -m torch.distributed.run --standalone --nproc_per_node 2 $(which shapo) train --data DATA/train
    --val DATA/val --out RUN --epochs 40 --time-budget 80 --threads 1
  machine: 2-core CPU, shared with other jobs (torchrun, 2 processes x 1 thread)
  minutes: 65.5
  steps: 6400
  epochs: 16
  train_images_per_second: 14.23
  stopped_early: false
  weights: RUN/detector.pt (the best validation epoch, 11) copied to src/shapo_cli/data/detector_default.pt
  git_commit: 9b921cf + the session-2 working tree (detector code unchanged since 9b921cf)
  torch: 2.13.0+cpu
metrics_map_percent:
  val_best_epoch:
    iou25: 92.0
    iou50: 86.2
    5deg5cm: 25.0
    5deg10cm: 25.6
    10deg5cm: 54.5
    10deg10cm: 55.5
    mean_iou50_10deg10cm: 70.8
  test:
    iou25: 87.4
    iou50: 81.6
    5deg5cm: 24.3
    5deg10cm: 24.7
    10deg5cm: 50.4
    10deg10cm: 50.9
  test_frames: 240
  note: NOCS benchmark (spd flavour), single-shot (before optimize); synth test split = unseen instances
  test_command: python benchmarks/bench_detect.py --weights src/shapo_cli/data/detector_default.pt --test DATA/test
    --threads 2
speed:
  inference_ms_per_640x480_frame_1_thread: 37
  inference_note: 'benchmarks/bench_detect.py --weights ... --threads 1 at load 3.5 (2 threads on the shared machine:
    2196 ms, OpenMP waiting on a busy core; shapo infer uses 1 thread by default)'
  train_images_per_second_torchrun_2x1: 14.23
goals:
  centersnap_camera25_iou50_92.3:
    measured_test: 81.6
    met: false
  centersnap_camera25_10deg10cm_87.9:
    measured_test: 50.9
    met: false
  training_minutes_le_90:
    measured: 65.5
    met: true
  size_mb_le_20:
    measured: 8.44
    met: true
