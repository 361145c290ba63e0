# Plain LQR on the 16-state model (thesis section 5.3) on the same circle.
# The thesis printed R = 2 I but lost its Q; our default Q (config.DEFAULT_LQR_Q) is the
# square of each FS-LQR constant weight, positions weighted like their velocities (20^2).
# Its fastest closed-loop mode is near 11000 rad/s: the run sub-steps RK4 automatically.
name: lqr_circle
controller:
  kind: lqr
  r: {thrust: 2.0, tau_x: 2.0, tau_y: 2.0, tau_z: 2.0}
reference:
  kind: circle
simulation:
  duration: 15.0
  dt: 0.001
