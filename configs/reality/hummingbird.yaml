# An AscTec Hummingbird (RotorPy's parameter file) on the thesis circle: mass 0.5 kg,
# J = diag(3.65, 3.68, 7.03)e-3 kg m^2, X layout, arm 0.17 m, k_eta 5.57e-6, k_m 1.36e-7,
# rotor speed <= 1500 rad/s (12.5 N per rotor), motor time constant 5 ms; the thesis's 1 m pole.
name: hummingbird
plant:
  mass: 0.5
  inertia: [3.65e-3, 3.68e-3, 7.03e-3]
reference: {kind: circle}
actuators:
  kind: rotors
  layout: x
  arm_length: 0.17
  yaw_moment_coefficient: 0.024417   # m, 1.36e-7 / 5.57e-6
  min_rotor_thrust: 0.0
  max_rotor_thrust: 12.5             # N
  time_constant: 0.005               # s
