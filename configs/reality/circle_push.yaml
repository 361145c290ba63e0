# The thesis circle with a push: an impulse of 0.1 N s along +x on the drone at t = 5 s
# (e.g. a 0.1 s shove of 1 N), applied as an exact velocity jump.
name: circle_push
reference: {kind: circle}
disturbances:
  pushes:
    - {time: 5.0, target: drone, impulse: [0.1, 0.0, 0.0]}   # s, N s
