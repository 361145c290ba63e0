# The thesis's FS-LQR (section 4.6) flying from hover at the origin to (1, 1, 1) m
# (section 5.2.2, Figs 5.10-5.13).  No integrator on x and y: the resonators' poles on
# the imaginary axis still make the error converge.
name: setpoint
controller:
  kind: fslqr
reference:
  kind: setpoint
  position: [1.0, 1.0, 1.0]   # m
simulation:
  duration: 15.0
  dt: 0.001
