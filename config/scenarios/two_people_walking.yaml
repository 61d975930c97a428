# Two people moving: one walks across the room and bounces at the ends, the other wanders.
name: two_people_walking
description: One person crossing between pan -70 and +70 deg, one random-walking on the right.
seed: 3
background: room
objects:
  - id: person_walker
    source: camera
    pan_deg: -60.0
    tilt_deg: 4.0
    height_deg: 28.0
    motion:
      type: crossing
      speed_deg: 8.0          # deg/s; positive = towards the camera's left
      pan_range_deg: [-70, 70]
      wrap: false             # bounce at the ends
  - id: person_wanderer
    source: astronaut
    pan_deg: -30.0
    tilt_deg: 0.0
    height_deg: 28.0
    flip: true
    motion:
      type: random_walk
      speed_deg: 5.0          # RMS speed, deg/s
      pan_range_deg: [-80, 10]
      tilt_range_deg: [-10, 10]
