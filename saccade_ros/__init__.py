"""saccade_ros: an active-inference saccade agent for pan/tilt cameras."""

__version__ = "0.1.0"
