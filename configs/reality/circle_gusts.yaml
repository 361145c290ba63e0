# The thesis circle in gusts: a first-order Gauss-Markov force per axis, 0.2 N standard deviation
# horizontally (0.1 N vertically), correlation time 0.5 s, seeded by noise.seed.
name: circle_gusts
reference: {kind: circle}
noise:
  seed: 1
disturbances:
  gusts:
    std: [0.2, 0.2, 0.1]     # N
    time_constant: 0.5       # s
