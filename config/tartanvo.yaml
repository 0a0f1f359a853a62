# tartanvo_node: every parameter with its default (see README.md, "The ROS 2 node").
# Use with: ros2 run tartanvo_ros tartanvo_node --ros-args --params-file config/tartanvo.yaml
# Floating-point parameters must be written with a decimal point (0.0, not 0): ROS parameter types are strict.
/**:
  ros__parameters:
    # Model file; empty = the bundled default model (the node exits if it is missing)
    checkpoint: ""
    # Matching stage: '' = the checkpoint's own, 'network' (PWC-Net) or 'dis' (OpenCV DIS)
    matcher: ""
    # DIS preset with the DIS matcher: '' = the checkpoint's, or one of ultrafast, fast, medium, balanced, balanced-sparse, balanced-lean (the bundled model's is 'balanced-lean'; 'balanced' is more accurate for ~1.7x its DIS time, README)
    dis_preset: ""
    # Motion estimate: 'network' (the pose network), 'refined' (network + robust epipolar Gauss-Newton on the same flow) or 'essential' (classical RANSAC essential matrix on the same flow)
    motion: "refined"
    # Arithmetic of the matching network: 'fp32' or 'bf16' (PWC-Net only; fast with AMX / AVX512-BF16 or CUDA; deviation from fp32 measured in the README)
    precision: "fp32"
    # What runs the pose network and PWC-Net's feature encoder on the CPU: 'auto' (ONNX Runtime when installed, else torch), 'torch' or 'onnxruntime' (pip install 'tartanvo_ros[onnx]'; faster, same outputs to ~1e-6, README)
    inference_backend: "auto"
    # Torch device: 'cpu', 'cuda' or 'cuda:N' (cuda without CUDA is a startup error)
    device: "cpu"
    # torch.set_num_threads for CPU inference (ONNX Runtime, when it runs, takes the same count); 0 = automatic (1 with the DIS matcher, all cores with the matching network)
    num_threads: 0
    # Overlap the stages of consecutive frames: the next frame is matched while the motion stage of the previous one runs (two worker threads; more frames per second near capacity); false: one frame at a time (lowest latency when the camera is faster than the node)
    overlap_stages: true
    # header.frame_id of the outputs (REP-105 odom frame)
    odom_frame: "odom"
    # child_frame_id of the odometry (REP-103 body frame)
    base_frame: "base_link"
    # Pose of the camera optical frame in base_frame: [x, y, z, roll, pitch, yaw] (m, rad) or [x, y, z, qx, qy, qz, qw]; used when TF has no transform
    camera_to_base: [0.0, 0.0, 0.0, -1.5707963268, 0.0, -1.5707963268]
    # Look up base_frame <- image frame_id once in TF (only if tf2_ros is importable)
    use_tf_extrinsic: true
    # Broadcast odom_frame -> base_frame on /tf (only if tf2_ros is importable)
    publish_tf: true
    # Publish /tartanvo/path (nav_msgs/Path)
    publish_path: false
    # Poses kept in /tartanvo/path (oldest dropped); publishing the path costs ~3-5 ms a frame per 1000 poses
    path_max_length: 1000
    # Transport of the image input: 'raw' (sensor_msgs/Image on 'image') or 'compressed' (sensor_msgs/CompressedImage, JPEG or PNG, on the resolved 'image' topic + '/compressed', as image_transport names it)
    image_transport: "raw"
    # Reliability of the image subscription ('best_effort' matches every publisher; 'reliable' only reliable ones). camera_info, scale and speed are always best effort (plus a latched camera_info subscription)
    qos_reliability: "best_effort"
    # History depth of the input subscriptions (the worker keeps only the newest image)
    qos_depth: 5
    # 'auto': images are rectified if the image topic's last name starts with image_rect, else they are undistorted when CameraInfo has distortion; 'true': never undistort; 'false': always treat as raw
    rectified_input: "auto"
    # Focal length x (px) used without CameraInfo; 0 = not set (wait for CameraInfo), else at least 0.001
    fx: 0.0
    # Focal length y (px) used without CameraInfo; 0 = not set, else at least 0.001
    fy: 0.0
    # Principal point x (px) used without CameraInfo
    cx: 0.0
    # Principal point y (px) used without CameraInfo
    cy: 0.0
    # plumb_bob D [k1, k2, p1, p2, k3] of the fx/fy/cx/cy camera (raw images are undistorted with it); all zero = none. Unused once CameraInfo arrives
    distortion: [0.0, 0.0, 0.0, 0.0, 0.0]
    # Metric scale of each step: 'none' (unit-length steps, up to scale), 'fixed', 'topic' (std_msgs/Float32 metres per frame on 'scale') or 'odometry' (speed on 'speed' times dt)
    scale_source: "none"
    # Message type on 'speed' for scale_source=odometry: 'odometry' (nav_msgs/Odometry) or 'twist' (geometry_msgs/TwistStamped)
    scale_odometry_type: "odometry"
    # scale_source=fixed: step length = this speed (m/s) times dt; takes precedence over fixed_step_m when both are > 0
    fixed_speed_mps: 0.0
    # scale_source=fixed: step length per frame (m), used when fixed_speed_mps is 0 (at least one of them > 0)
    fixed_step_m: 0.0
    # topic/odometry scale older than this (s) relative to the image (odometry) or received this long ago (topic) is not used: the frame is dropped as 'no_scale'
    scale_timeout_s: 0.5
    # Frames further apart than this (s) are not paired: pairing restarts
    max_gap_s: 1.0
    # Per-step translation std as a fraction of the step length
    cov_translation_rel: 0.05
    # Per-step translation std floor (m, or units without scale)
    cov_translation_floor_m: 0.001
    # Per-step rotation std (rad) of a reliable frame
    cov_rotation_rad: 0.002
    # Period of /diagnostics (s)
    diagnostics_period_s: 1.0
