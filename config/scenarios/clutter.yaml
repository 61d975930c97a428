# Distractor photos (a cup, a cat, a rocket, coins, the moon) all around the room and one
# person among them: the detector must find the person and ignore the rest.
name: clutter
description: Five distractor photos and one static person far from them.
seed: 4
background: room
objects:
  - {id: cup, source: coffee, pan_deg: 75.0, tilt_deg: 8.0, height_deg: 26.0}
  - {id: cat, source: chelsea, pan_deg: 35.0, tilt_deg: -4.0, height_deg: 26.0}
  - {id: rocket, source: rocket, pan_deg: -5.0, tilt_deg: -10.0, height_deg: 26.0}
  - {id: coins, source: coins, pan_deg: -35.0, tilt_deg: 12.0, height_deg: 24.0}
  - {id: moon, source: moon, pan_deg: 0.0, tilt_deg: 20.0, height_deg: 18.0}
  - {id: person_0, source: camera, pan_deg: -80.0, tilt_deg: 0.0, height_deg: 28.0}
