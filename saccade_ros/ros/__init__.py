"""The ROS side the nodes share: message conversion, CDR, QoS, parameters, the runner."""
