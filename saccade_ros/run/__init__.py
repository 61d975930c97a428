"""Run tooling without ROS: process supervision, run reports, bag helpers."""
