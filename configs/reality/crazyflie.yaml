# A Bitcraze Crazyflie 2.0 (RotorPy's parameter file) on the thesis circle: mass 0.03 kg,
# J = diag(1.43, 1.43, 2.89)e-5 kg m^2, X layout, arm 0.043 m, k_eta 2.3e-8 N/(rad/s)^2,
# k_m 7.8e-10 N m/(rad/s)^2 (k_m/k_eta = 0.0339 m), rotor speed <= 2500 rad/s
# (0.144 N per rotor, hover needs 0.074 N), motor time constant 72 ms; the thesis's 1 m pole
# and weights, designed on this plant.
name: crazyflie
plant:
  mass: 0.03
  inertia: [1.43e-5, 1.43e-5, 2.89e-5]
reference: {kind: circle}
actuators:
  kind: rotors
  layout: x
  arm_length: 0.043
  yaw_moment_coefficient: 0.033913   # m, 7.8e-10 / 2.3e-8
  min_rotor_thrust: 0.0
  max_rotor_thrust: 0.14375          # N, 2.3e-8 (2500 rad/s)^2
  time_constant: 0.072               # s
