# No objects at all: the agent can only search (every block should end up "empty").
name: empty_room
description: The procedural room with nobody in it.
seed: 2
background: room
objects: []
