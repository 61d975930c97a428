"""The three rclpy nodes: camera_driver, yolo_detector, aif_planner."""
