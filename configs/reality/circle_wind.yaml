# The thesis circle in a constant 0.5 N wind along +x (inertial), from t = 0.
name: circle_wind
reference: {kind: circle}
disturbances:
  wind:
    force: [0.5, 0.0, 0.0]   # N
