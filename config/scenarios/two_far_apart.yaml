# Two static people 140 deg apart: finding one must not end the search for the other.
name: two_far_apart
description: Two static people, at pan -70 deg and +70 deg.
seed: 8
background: room
objects:
  - id: person_right
    source: camera
    pan_deg: -70.0
    tilt_deg: 4.0
    height_deg: 28.0
  - id: person_left
    source: astronaut
    pan_deg: 70.0
    tilt_deg: 0.0
    height_deg: 28.0
    flip: true
