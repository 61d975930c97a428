# One person in the far corner of the joint range: pan -88 deg (the camera's right edge is
# -90 deg), 24 deg below the horizon (the lowest tilt row). Search must reach the corner
# fixation; a tracker must hold a target it can only just centre.
name: far_corner
description: One static person at pan -88 deg, tilt +24 deg, at the edge of the joint range.
seed: 5
background: room
objects:
  - id: person_0
    source: astronaut
    pan_deg: -88.0
    tilt_deg: 24.0
    height_deg: 28.0
