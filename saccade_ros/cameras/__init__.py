"""Pan/tilt cameras (simulated and hardware) behind one ROS-free interface."""
