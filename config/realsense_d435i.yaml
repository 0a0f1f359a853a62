# tartanvo_node beside a RealSense D435i (realsense2_camera 4.x, left infrared camera, e.g. 848x480 @ 30 Hz).
#   ros2 run tartanvo_ros tartanvo_node --ros-args -r image:=/camera/camera/infra1/image_rect_raw \
#       -r camera_info:=/camera/camera/infra1/camera_info --params-file config/realsense_d435i.yaml
# Start the camera with the IR emitter off (depth_module.emitter_enabled:=0): the projected dot pattern moves
# with the camera and looks like static texture to visual odometry.
/**:
  ros__parameters:
    rectified_input: "auto"          # image_rect_raw is rectified (its CameraInfo has D = 0): used as is
    qos_reliability: "best_effort"   # matches the driver's reliable or best-effort image publishers
    qos_depth: 2
    scale_source: "none"             # set 'odometry' + remap speed:=/wheel/odom on a wheeled robot
    max_gap_s: 0.3
    num_threads: 0                   # automatic: 1 with the DIS matcher, all cores with the matching network
    device: "cpu"                    # "cuda" on a Jetson / GPU machine with CUDA-enabled torch
    odom_frame: "odom"
    base_frame: "base_link"
    # With tf2_ros (full ROS install) the extrinsic comes from TF: base_link <- camera_infra1_optical_frame
    # (the robot's base_link -> camera_link plus the driver's camera_link -> optical frames). Fallback used
    # without TF: camera at the base origin looking along base_link x.
    use_tf_extrinsic: true
    camera_to_base: [0.0, 0.0, 0.0, -1.5707963268, 0.0, -1.5707963268]
    publish_tf: true
    publish_path: false
