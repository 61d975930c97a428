# saccade_ros parameter profile: sim. A ROS 2 parameter file: pass it to any node with
#   --ros-args --params-file config/sim.yaml
# or to the orchestrator with --profile sim. Keys use the /** wildcard so the file applies
# whatever namespace the nodes run in.

# <camera_driver>
/**/camera_driver:
  ros__parameters:
    # The simulated pan/tilt camera (docs/cameras.md); every parameter is read-only.
    driver: sim
    scenario: one_person       # config/scenarios/<name>.yaml, or a path to your own YAML
    seed: -1                   # -1 = the scenario's own seed
    frame_id: camera_optical_frame
    frame_rate: 15.0           # Hz, image_raw
    joint_state_rate: 30.0     # Hz, joint_states
    image_reliability: reliable
    image_depth: 1
    width: 640
    height: 480
    hfov: 1.0472               # 60 deg
    vfov: 0.7854               # 45 deg
    pan_min: -1.5708           # -90 deg (pan positive = camera turns left)
    pan_max: 1.5708            # +90 deg
    tilt_min: -0.5236          # -30 deg (tilt positive = camera points down)
    tilt_max: 0.5236           # +30 deg
    pan_speed: 2.0944          # rad/s, 120 deg/s
    tilt_speed: 1.5708         # rad/s, 90 deg/s
    latency: 0.05              # s, command -> start of the move
    exposure: 0.02             # s, frames taken while moving are blurred over this
    initial_pan: 0.0
    initial_tilt: 0.0
    publish_ground_truth: true # sim/ground_truth, for metrics only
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
    publish_debug_image: true
    diagnostics_period: 1.0
    # Frames captured while the camera moves get no detections (docs/perception.md), by
    # the planner's settle rule: keep these equal to aif_planner's.
    skip_moving_frames: true
    settle_tolerance: 0.01
    velocity_tolerance: 0.02
    dwell_time: 0.15
# </yolo_detector>

# <aif_planner>
/**/aif_planner:
  ros__parameters:
    # grid over the sim camera's joint range (SIM_LIMITS): 9 x 4 blocks of 20 x 15 deg,
    # FOV 3 x 3 blocks (hfov 60 deg, vfov 45 deg, a block = a third of the FOV)
    pan_min: -1.5708
    pan_max: 1.5708
    tilt_min: -0.5236
    tilt_max: 0.5236
    hfov: 1.0472
    vfov: 0.7854
    grid_k: 0
    grid_l: 0
    cells_across: 3
    # The job (docs/planner.md "The job's model"): search until a person is found, centre
    # and follow them, look again when lost; unseen space slowly becomes uncertain again.
    # The paper's model: mode search or track, hit_rate 1, false_alarm_rate 0,
    # belief_relax_time 0, target_speed 0, evidence_time 0, partial_visibility false,
    # fine_pointing false.
    mode: hunt                 # search until found, then track; search again when lost
    target_classes: [0]        # COCO person
    backend: numpy
    preference: 24.0           # search: nats for a person anywhere in view
    track_preference: 2.3      # hunt: nats for the held person centred; x hit 0.9 = 2.07,
                               # under a never-seen view's information gain (~2.2 nats): the
                               # camera glances at space never seen, not at space seen lately
    prior_present: 0.5
    hit_rate: 0.9              # calibrated sensor (docs/planner.md "Evidence")
    false_alarm_rate: 0.02
    evidence_time: 0.25        # s: frames closer than this count as part of one look
    partial_visibility: true   # a miss counts by the visible fraction of each block
    edge_margin: 0.1           # image border where a person is cut off and missed
    persistent_position: true  # a person keeps its place: re-seeing one part adds little
    belief_decay: 0.0
    belief_relax_time: 120.0   # s: unseen blocks become uncertain again (keep looking)
    target_speed: 0.05         # rad/s (3 deg/s): a person's belief spreads to neighbours
    target_speed_tilt: 0.01    # rad/s (0.6 deg/s)
    planning_horizon: 0.1      # s
    found_threshold: 0.9
    lost_threshold: 0.5
    hold_time: 1.0             # s: a held person survives missed frames this long
    hold_speed: 0.26           # rad/s (15 deg/s): a walking person is held more strongly
    track_target: first        # first | nearest | most_confident
    fine_pointing: true        # point at the person's box, not the block centre
    pointing_deadband: 0.08    # of the image: re-point when the person drifts further
    pointing_lead_time: 0.0    # s
    saccade_cost: 0.0
    settle_tolerance: 0.01     # rad
    velocity_tolerance: 0.02   # rad/s
    dwell_time: 0.15           # s
    max_stamp_age: 1.0         # s
    command_period: 1.0        # s
# </aif_planner>
