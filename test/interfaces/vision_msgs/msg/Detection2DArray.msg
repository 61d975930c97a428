# Every detection of one image.
std_msgs/Header header
Detection2D[] detections
