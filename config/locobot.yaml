# saccade_ros parameter profile: locobot. A ROS 2 parameter file: pass it to any node with
#   --ros-args --params-file config/locobot.yaml
# or to the orchestrator with --profile locobot. Keys use the /** wildcard so the file applies
# whatever namespace the nodes run in.

# <camera_driver>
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
    image_reliability: reliable
    image_depth: 1
    publish_debug_image: false
    diagnostics_period: 1.0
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
    mode: search
    target_classes: [0]
    backend: numpy
    preference: 16.0
    prior_present: 0.5
    hit_rate: 0.9
    false_alarm_rate: 0.05
    belief_decay: 0.0
    saccade_cost: 0.5          # nats per block: spare the servos long swings
    settle_tolerance: 0.01
    velocity_tolerance: 0.02
    dwell_time: 0.3
    max_stamp_age: 1.0
    command_period: 1.0
# </aif_planner>
