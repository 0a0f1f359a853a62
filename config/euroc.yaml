# tartanvo_node beside an EuRoC MAV bag (cam0: 752x480 mono8, 20 Hz, raw images with radial-tangential distortion).
#   ros2 run tartanvo_ros tartanvo_node --ros-args -r image:=/cam0/image_raw -r camera_info:=/cam0/camera_info \
#       --params-file config/euroc.yaml
# The original EuRoC bags carry no CameraInfo: the calibration below (cam0/sensor.yaml) is used until a CameraInfo
# arrives on camera_info (then that one wins). Raw images are undistorted before the network.
/**:
  ros__parameters:
    fx: 458.654
    fy: 457.296
    cx: 367.215
    cy: 248.375
    distortion: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0]
    rectified_input: "auto"          # /cam0/image_raw is not image_rect*: undistort with the parameters or CameraInfo
    # Camera drivers and `ros2 bag play` publish images best-effort or reliable; best_effort matches both.
    qos_reliability: "best_effort"
    scale_source: "none"             # monocular: unit-length steps (up to scale); EuRoC has no wheel odometry
    max_gap_s: 0.5                   # 20 Hz stream: a 0.5 s hole restarts pairing
    num_threads: 0                   # automatic: 1 torch thread with the bundled DIS model (OpenCV DIS uses the cores)
    odom_frame: "odom"
    base_frame: "base_link"
    # Default extrinsic: camera looks along base_link x. To report the EuRoC body (IMU) frame instead, use cam0's
    # T_BS from sensor.yaml as [x, y, z, qx, qy, qz, qw]:
    # base_frame: "imu4"
    # camera_to_base: [-0.0216401454975, -0.064676986768, 0.00981073058949, -0.00770718, 0.01049932, 0.7017528, 0.71230146]
    camera_to_base: [0.0, 0.0, 0.0, -1.5707963268, 0.0, -1.5707963268]
    publish_path: true
    path_max_length: 5000
