# The thesis circle (configs/circle.yaml) flown through four rotors with the AscTec Hummingbird's
# numbers (RotorPy's parameter file): X layout, arm 0.17 m, k_eta 5.57e-6 N/(rad/s)^2,
# k_m 1.36e-7 N m/(rad/s)^2 (yaw-moment coefficient k_m/k_eta = 0.0244 m), rotor speed at most
# 1500 rad/s (12.5 N per rotor), motor time constant 5 ms.  Everything else is the thesis's.
name: circle_rotors
reference: {kind: circle}
actuators:
  kind: rotors
  layout: x
  arm_length: 0.17                  # m
  yaw_moment_coefficient: 0.024417  # m, k_m / k_eta
  min_rotor_thrust: 0.0             # N
  max_rotor_thrust: 12.5            # N, k_eta (1500 rad/s)^2
  time_constant: 0.005              # s, first-order motor lag
