# The thesis circle in 0.5 N of wind (circle_wind.yaml) with the thesis's future-work double filter
# on x and y: 500/(s^2 + 9) + 20/s.  The integrator is the internal model of the constant force
# that the resonator lacks.
name: circle_wind_double_filter
reference: {kind: circle}
controller:
  kind: fslqr
  state_weights:
    x: {resonator_integrator: {gain: 500.0, omega: 3.0, integral_gain: 20.0}}
    y: {resonator_integrator: {gain: 500.0, omega: 3.0, integral_gain: 20.0}}
disturbances:
  wind:
    force: [0.5, 0.0, 0.0]   # N
