"""rclpy nodes and the message conversion helpers they share (the only ROS-aware code)."""
