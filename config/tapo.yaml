# saccade_ros parameter profile: tapo. A ROS 2 parameter file: pass it to any node with
#   --ros-args --params-file config/tapo.yaml
# or to the orchestrator with --profile tapo. Keys use the /** wildcard so the file applies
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
    # Tapo C200: pan about +-170 deg, tilt about -5..+35 deg. The planner stays inside the
    # driver's soft limits (pan +-160 deg, tilt -5..+30 deg; tilt positive = down).
    # Field of view: about 69 x 40 deg at the stream's 16:9 crop; measure yours.
    # -> 14 x 3 blocks of 22.9 x 11.7 deg, FOV 3 x 3: one row of fixations, 5 to cover.
    pan_min: -2.7925
    pan_max: 2.7925
    tilt_min: -0.0873
    tilt_max: 0.5236
    hfov: 1.2
    vfov: 0.7
    grid_k: 0
    grid_l: 0
    cells_across: 3
    mode: search
    target_classes: [0]
    backend: numpy
    preference: 16.0
    prior_present: 0.5
    # a real detector misses and hallucinates: calibrated evidence, and a slow decay so
    # people who walk in are found on a re-visit
    hit_rate: 0.9
    false_alarm_rate: 0.05
    belief_decay: 0.02
    saccade_cost: 0.0
    # the pose is an open-loop estimate in whole degrees and the RTSP stream lags by up to
    # a second: wide tolerance, long dwell, generous stamp age
    settle_tolerance: 0.02
    velocity_tolerance: 0.02
    dwell_time: 1.5
    max_stamp_age: 3.0
    joint_history_sec: 10.0
    command_period: 3.0
# </aif_planner>
