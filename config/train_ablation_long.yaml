# Longer runs (2000 steps, another seed) of the key ablation pair, layer+rcr vs no layer+rcr:
# python -m tartanvo_ros.training.ablation --config config/train_ablation_long.yaml --only "layer+rcr" "no layer+rcr"
# short runs on exact flow (+ synthetic matcher noise) of a FIXED 90-deg camera (like TartanAir's), so that
# only RCR varies the intrinsics. The ablation script switches the intrinsics layer, RCR and the loss.
seed: 11
out_dir: data/training/ablation_long
model:
  pose_width: 0.25
  intrinsics_layer: true
data:
  train_scenes: {room: [0, 1, 2, 3, 4, 5], corridor: [0, 1], outdoor: [0, 1]}
  val_scenes: {room: [100, 101], corridor: [100], outdoor: [100]}
  hfov_deg: [90.0, 90.0]
  principal_jitter: 0.0
  dis_preset: medium
pool:
  dir: data/training/pool
  train_count: 0
  val_count: 0
  exact_count: 3000
  workers: 1
train:
  steps: 2000
  batch_size: 16
  dis_fraction: 0.0
  lr: 0.001
  lr_min: 0.00001
  warmup_steps: 50
  loss: up_to_scale
  rcr: {probability: 0.8, scale: [1.0, 2.2], aspect_jitter: 0.1}
  val_every: 500
  val_exact_count: 256
  max_minutes: 12
  threads: 1
