# An empty room until a person steps in after 20 s, 10 deg to the left of where the camera
# starts: space a search has covered by then. Does the agent keep looking?
name: late_arrival
description: Nobody for 20 s, then one static person at pan +10 deg, in space already searched.
seed: 7
background: room
objects:
  - id: person_late
    source: astronaut
    pan_deg: 10.0
    tilt_deg: 4.0
    height_deg: 28.0
    appear_s: 20.0            # s of simulated time; disappear_s would make it leave again
