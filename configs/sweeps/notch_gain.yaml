# Sweep of the x/y resonator ("notch") gain of the FS-LQR on the thesis's circle.
#
# The thesis weights x and y with 500/(s^2 + 9): a resonator at the circle's 3 rad/s.
# Its gain sets how hard the LQR fights the periodic tracking error.  This sweep moves
# the x and y gains together (zip) over 16 values and keeps every other weight at the
# thesis's value.  Run it with
#
#   poledrone sweep configs/sweeps/notch_gain.yaml            # -> results/sweeps/notch_gain/
#   poledrone sweep configs/sweeps/notch_gain.yaml --rank-by max_pole_tilt_deg
#
# and add points later with --grid (same paths); the finished ones are skipped.
name: notch_gain
controller:
  kind: fslqr           # state_weights.x/y default to {resonator: {gain: 500, omega: 3}}
reference:
  kind: circle
  radius: 0.5           # m
  omega: 3.0            # rad/s, the resonators' frequency
  height: 1.0           # m
simulation:
  duration: 15.0        # s; metrics over the last third (10-15 s)
  dt: 0.001             # s
sweep:
  zip: true             # pair the x and y values instead of their 16 x 16 product
  grid:
    controller.state_weights.x.resonator.gain: linspace(100, 1600, 16)
    controller.state_weights.y.resonator.gain: linspace(100, 1600, 16)
