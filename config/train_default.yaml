# Training of the bundled default model (tartanvo_ros/models/tartanvo_ros_default.pt):
# VOFlowRes (width 0.25) on DIS flow (cached pool) + noisy exact flow of the synthetic scenes, with the
# intrinsics layer, random crop-and-resize and the up-to-scale loss. Run: tartanvo-train --config config/train_default.yaml
seed: 0
out_dir: data/training/default
model:
  pose_width: 0.25
  intrinsics_layer: true
data:
  # scene kind -> seeds; the splits own disjoint scenes (evaluation uses seeds >= 200)
  train_scenes: {room: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9], corridor: [0, 1, 2, 3], outdoor: [0, 1, 2, 3]}
  val_scenes: {room: [100, 101], corridor: [100], outdoor: [100]}
  hfov_deg: [70.0, 100.0]
  principal_jitter: 0.05
  dis_preset: medium
  profile_weights: {mav-easy: 1.0, mav-medium: 1.5, mav-difficult: 1.5, handheld: 2.0, car: 1.0, random: 2.0, rotation: 1.0}
pool:
  dir: data/training/pool
  train_count: 2400
  val_count: 192
  exact_count: 12000
  workers: 2
train:
  steps: 12000
  batch_size: 32
  dis_fraction: 0.5
  noise_strength: 1.0
  lr: 0.001
  lr_min: 0.00001
  warmup_steps: 200
  grad_clip: 5.0
  loss: up_to_scale
  rcr: {probability: 0.8, scale: [1.0, 2.2], aspect_jitter: 0.1}
  val_every: 250
  val_exact_count: 256
  resume_every_s: 180
  max_minutes: 66
  threads: 1
