# saccade_ros parameter profile: sim. A ROS 2 parameter file: pass it to any node with
#   --ros-args --params-file config/sim.yaml
# or to the orchestrator with --profile sim. Keys use the /** wildcard so the file applies
# whatever namespace the nodes run in.

# <camera_driver>
# </camera_driver>

# <yolo_detector>
# </yolo_detector>

# <aif_planner>
# </aif_planner>
