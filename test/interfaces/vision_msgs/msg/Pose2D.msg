# A position and a rotation (rad) in an image.
vision_msgs/Point2D position
float64 theta
