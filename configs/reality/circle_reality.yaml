# Every effect at once on the thesis circle: Hummingbird rotors, 10 ms latency, a 500 Hz
# controller, 0.5 N of wind and a 0.1 kg uniform-rod pole.
name: circle_reality
reference: {kind: circle}
plant:
  pole_mass: 0.1
  pole_kind: uniform_rod
controller:
  kind: fslqr
  sample_time: 0.002
  delay: 0.01
actuators:
  kind: rotors
  layout: x
  arm_length: 0.17
  yaw_moment_coefficient: 0.024417
  max_rotor_thrust: 12.5
  time_constant: 0.005
disturbances:
  wind:
    force: [0.5, 0.0, 0.0]
