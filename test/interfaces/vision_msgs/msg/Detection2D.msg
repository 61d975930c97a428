# One detected object in an image.
std_msgs/Header header
ObjectHypothesisWithPose[] results
BoundingBox2D bbox
string id
