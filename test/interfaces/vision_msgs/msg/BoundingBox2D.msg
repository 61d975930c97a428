# An axis-aligned box (theta 0) or a rotated one, in pixels of the image.
vision_msgs/Pose2D center
float64 size_x
float64 size_y
