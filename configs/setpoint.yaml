# The thesis's FS-LQR (section 4.6) flying from hover at the origin to (1, 1, 1) m
# (section 5.2.2, Figs 5.10-5.13).  No integrator on x and y: the error converges because
# nothing pushes the drone (the resonators 500/(s^2 + 9) have no pole at s = 0, so a constant
# force would leave an offset on x and y; results/thesis.md shows it).
name: setpoint
controller:
  kind: fslqr
reference:
  kind: setpoint
  position: [1.0, 1.0, 1.0]   # m
simulation:
  duration: 15.0
  dt: 0.001
