# The thesis circle with the double filter of the thesis's future work (chapter 6): a resonator
# at 3 rad/s plus an integrator on x and y, gain/(s^2 + omega^2) + integral_gain/s, so that x and
# y also reject a constant force (the resonators alone have no pole at s = 0). The integral gain
# 20 is the smallest tried whose integrator mode decays as fast as the thesis loop's slowest
# mode (results/thesis.md shows the trial).
name: double_filter_circle
controller:
  kind: fslqr
  state_weights:
    x: {resonator_integrator: {gain: 500, omega: 3.0, integral_gain: 20}}
    y: {resonator_integrator: {gain: 500, omega: 3.0, integral_gain: 20}}
reference:
  kind: circle
  radius: 0.5
  omega: 3.0
  height: 1.0
simulation:
  duration: 15.0
  dt: 0.001
