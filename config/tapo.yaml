# saccade_ros parameter profile: tapo. A ROS 2 parameter file: pass it to any node with
#   --ros-args --params-file config/tapo.yaml
# or to the orchestrator with --profile tapo. Keys use the /** wildcard so the file applies
# whatever namespace the nodes run in.

# <camera_driver>
/**/camera_driver:
  ros__parameters:
    # Tapo C200/C210 (docs/cameras.md). Every parameter is read-only; set at least
    # tapo.host, tapo.rtsp_user and the two passwords (or the environment variables
    # TAPO_RTSP_PASSWORD / TAPO_CONTROL_PASSWORD, which keep them out of this file).
    driver: tapo
    frame_id: camera_optical_frame
    frame_rate: 15.0           # Hz; poll rate is twice this: keep >= the camera's stream rate
    joint_state_rate: 30.0     # Hz, dead-reckoned joint_states
    image_reliability: reliable
    image_depth: 1
    width: 640                 # frames are resized to width x height (tapo.resize)
    height: 360                # 16:9 like both Tapo streams
    hfov: 1.2                  # rad, ~69 deg: measure yours (docs/cameras.md)
    vfov: 0.7                  # rad, ~40 deg
    pan_min: -2.7925           # -160 deg (pan positive = camera turns left); the mechanics
    pan_max: 2.7925            # +160 deg   stop near +-170 deg
    tilt_min: -0.0873          # -5 deg (tilt positive = camera points down)
    tilt_max: 0.5236           # +30 deg
    pan_speed: 0.5236          # rad/s, 30 deg/s: the move-time model, measure yours
    tilt_speed: 0.3491         # rad/s, 20 deg/s
    latency: 0.4               # s, from moveMotor to the start of the motion
    initial_pan: 0.0           # rad, moved to after start-up (home = tapo.home_pan)
    initial_tilt: 0.0
    publish_ground_truth: false
    tapo:
      host: ""                 # camera IP, e.g. 192.168.1.20 (Tapo app > camera > Device info)
      control_user: admin      # pan/tilt login: admin + your TP-Link (Tapo app) password
      control_password: ""     # empty = $TAPO_CONTROL_PASSWORD
      rtsp_user: ""            # camera account (Tapo app > camera > Advanced settings)
      rtsp_password: ""        # empty = $TAPO_RTSP_PASSWORD
      stream_quality: hd       # hd = /stream1, sd = /stream2 (lighter, 640x360)
      rtsp_port: 554
      rtsp_transport: tcp
      rtsp_timeout: 5.0        # s without a frame before reconnecting
      frame_latency: 0.0       # s subtracted from arrival stamps (measure: docs/cameras.md)
      resize: true
      min_step: 0.0349         # rad, 2 deg: smaller corrections are not sent
      settle_time: 0.3         # s, still "moving" after the modelled end of a move
      calibrate_on_start: true # calibration sweep at start-up (~25 s): known home
      rezero_on_end_stop: true # calibrate + retry once when a move hits the end stop
      calibration_time: 25.0   # s
      home_pan: 0.0            # rad, where calibration leaves the camera
      home_tilt: 0.0
      invert_pan: false        # true for a ceiling (upside-down) mount
      invert_tilt: false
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
    settle_tolerance: 0.02
    velocity_tolerance: 0.02
    dwell_time: 1.5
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
    # The job (docs/planner.md "The job's model"): search until a person is found, centre
    # and follow them, look again when lost; unseen space slowly becomes uncertain again.
    mode: hunt                 # search until found, then track; search again when lost
    target_classes: [0]
    backend: numpy
    preference: 24.0           # search: nats for a person anywhere in view
    track_preference: 2.3      # hunt: nats for the held person centred (x hit = 2.07: glances at unseen space)
    prior_present: 0.5
    # a real detector misses and hallucinates: calibrated evidence
    hit_rate: 0.9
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
    hold_time: 3.0            # s: a held person survives missed frames this long
    hold_speed: 0.26           # rad/s (15 deg/s): a walking person is held more strongly
    track_target: first        # first | nearest | most_confident
    fine_pointing: true        # point at the person's box, not the block centre
    pointing_deadband: 0.08    # of the image: re-point when the person drifts further
    pointing_lead_time: 0.0    # s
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
