# A few steps on one small scene (CI smoke test of tartanvo-train); not a useful model.
seed: 1
out_dir: data/training/smoke
model:
  pose_width: 0.125
  intrinsics_layer: true
data:
  train_scenes: {room: [0]}
  val_scenes: {room: [100]}
  hfov_deg: [70.0, 100.0]
  principal_jitter: 0.05
  dis_preset: ultrafast
pool:
  dir: data/training/pool_smoke
  train_count: 4
  val_count: 2
  exact_count: 8
  workers: 1
train:
  steps: 4
  batch_size: 4
  dis_fraction: 0.5
  warmup_steps: 1
  val_every: 2
  val_exact_count: 4
  threads: 1
