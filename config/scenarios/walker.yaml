# One person walking across the whole pan range and back at 10 deg/s (18 s each way):
# the agent must find the walker and follow it, or find it again after losing it.
name: walker
description: One person walking between pan -90 and +90 deg at 10 deg/s, back and forth.
seed: 6
background: room
objects:
  - id: person_walker
    source: camera
    height_deg: 28.0
    motion:
      type: waypoints
      waypoints:              # [t_s, pan_deg, tilt_deg], linear in between
        - [0.0, -90.0, 4.0]
        - [18.0, 90.0, 4.0]
        - [36.0, -90.0, 4.0]
      loop: true              # then again from the first point
