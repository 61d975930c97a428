# One person standing still, 40° to the camera's left: the default scenario.
# Format: docs/cameras.md, Scenarios. Angles in degrees; pan positive = to the camera's left,
# tilt positive = below the horizon; height_deg = angle the photo board subtends.
name: one_person
description: One static person (astronaut photo) 40 deg to the left, slightly below the horizon.
seed: 1
background: room
objects:
  - id: person_0
    source: astronaut
    pan_deg: 40.0
    tilt_deg: 4.0
    height_deg: 28.0
    motion: {type: static}
