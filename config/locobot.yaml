# saccade_ros parameter profile: locobot. A ROS 2 parameter file: pass it to any node with
#   --ros-args --params-file config/locobot.yaml
# or to the orchestrator with --profile locobot. Keys use the /** wildcard so the file applies
# whatever namespace the nodes run in.

# <camera_driver>
/**/camera_driver:
  ros__parameters:
    # LoCoBot WX250s (Interbotix stack; docs/cameras.md). Every parameter is read-only.
    driver: locobot
    frame_id: locobot/camera_color_optical_frame  # the Interbotix TF frame of the colour camera
    frame_rate: 30.0           # Hz; poll rate is twice this: keep >= the RealSense colour rate
    joint_state_rate: 30.0     # Hz, republished from /locobot/joint_states
    image_reliability: reliable
    image_depth: 1
    width: 640                 # the RealSense colour stream (rs_camera default 640x480)
    height: 480
    hfov: 1.2043               # rad, D435 colour ~69 deg: measure yours (docs/cameras.md)
    vfov: 0.7330               # rad, ~42 deg
    pan_min: -1.5708           # URDF: pan +-pi/2 (pan positive = camera turns left)
    pan_max: 1.5708
    tilt_min: -0.3             # URDF allows -pi/2..1.309; this is the useful sub-range
    tilt_max: 0.9              # (tilt positive = camera points down)
    publish_ground_truth: false
    locobot:
      command_interface: interbotix   # real robot (xs_sdk); ros2_control for Gazebo
      image_topic: /locobot/camera/color/image_raw  # realsense-ros 4.x: .../camera/camera/color/...
      joint_states_topic: /locobot/joint_states
      group_command_topic: /locobot/commands/joint_group
      group_name: camera
      controller_command_topic: /locobot/camera_controller/commands
      pan_joint: pan
      tilt_joint: tilt
      position_tolerance: 0.02 # rad, "moving" while farther than this from the target
      velocity_threshold: 0.02 # rad/s
      move_timeout: 5.0        # s, then a target that was not reached is reported
      state_timeout: 1.0       # s without joint states = stale
      use_header_stamp: true   # frames keep the RealSense capture stamp
      image_reliability: best_effort  # matches reliable and best-effort publishers
# </camera_driver>

# <yolo_detector>
/**/yolo_detector:
  ros__parameters:
    # Offline default: the packaged SSDLite person detector. For YOLOv10n set
    # backend: onnx and model_path: models/yolov10n_int8.onnx (scripts/export_yolo.py).
    backend: ssd
    model_path: ""
    providers: ["auto"]        # TensorRT -> CUDA -> CPU, whichever onnxruntime has
    threads: 0
    graph_optimization: all
    input_size: 0              # 0 = the model's own input size
    score_threshold: 0.5
    iou_threshold: 0.45
    classes: ["person"]
    max_detections: 100
    image_reliability: best_effort  # matches reliable and best-effort cameras
    image_depth: 1
    publish_debug_image: false
    diagnostics_period: 1.0
    # Frames captured while the camera moves get no detections (docs/perception.md), by
    # the planner's settle rule: keep these equal to aif_planner's.
    skip_moving_frames: true
    settle_tolerance: 0.01
    velocity_tolerance: 0.02
    dwell_time: 0.3
# </yolo_detector>

# <aif_planner>
/**/aif_planner:
  ros__parameters:
    # LoCoBot pan/tilt (Dynamixel): pan +-pi/2, tilt -pi/2..1.309 rad. Useful sub-range for
    # a camera on a mobile base: tilt -0.3 (slightly up) .. 0.9 rad (52 deg down).
    # RealSense D435 colour: hfov 69 deg, vfov 42 deg -> 8 x 5 blocks, FOV 3 x 3.
    pan_min: -1.5708
    pan_max: 1.5708
    tilt_min: -0.3
    tilt_max: 0.9
    hfov: 1.2043
    vfov: 0.7330
    grid_k: 0
    grid_l: 0
    cells_across: 3
    # The job (docs/planner.md "The job's model"): search until a person is found, centre
    # and follow them, look again when lost; unseen space slowly becomes uncertain again.
    mode: hunt                 # search until found, then track; search again when lost
    target_classes: [0]
    backend: numpy
    preference: 24.0           # search: nats for a person anywhere in view
    track_preference: 2.3      # hunt: nats for the held person centred (x hit = 2.07: glances at unseen space)
    prior_present: 0.5
    hit_rate: 0.9              # a real detector misses and hallucinates
    false_alarm_rate: 0.05
    evidence_time: 0.25        # s: frames closer than this count as part of one look
    partial_visibility: true   # a miss counts by the visible fraction of each block
    edge_margin: 0.1           # image border where a person is cut off and missed
    persistent_position: true  # a person keeps its place: re-seeing one part adds little
    belief_decay: 0.0
    belief_relax_time: 120.0   # s: unseen blocks become uncertain again (keep looking)
    target_speed: 0.05         # rad/s (3 deg/s): a person's belief spreads to neighbours
    target_speed_tilt: 0.01    # rad/s
    planning_horizon: 0.1      # s
    found_threshold: 0.9
    lost_threshold: 0.5
    hold_time: 1.0            # s: a held person survives missed frames this long
    hold_speed: 0.26           # rad/s (15 deg/s): a walking person is held more strongly
    track_target: first        # first | nearest | most_confident
    fine_pointing: true        # point at the person's box, not the block centre
    pointing_deadband: 0.08    # of the image: re-point when the person drifts further
    pointing_lead_time: 0.0    # s
    saccade_cost: 0.5          # nats per block: spare the servos long swings
    settle_tolerance: 0.01
    velocity_tolerance: 0.02
    dwell_time: 0.3
    max_stamp_age: 1.0
    command_period: 1.0
# </aif_planner>
