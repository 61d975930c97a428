# A class guess with a 3D pose (unused by 2D detectors).
ObjectHypothesis hypothesis
geometry_msgs/PoseWithCovariance pose
