# The thesis's FS-LQR (section 4.6) tracking a circle at constant height (section 5.2.2):
# x_ref = 0.5 sin(3 t), y_ref = 0.5 cos(3 t), z_ref = 1 m, from hover at the origin.
# Every omitted field takes the thesis's value: resonator 500/(s^2 + 9) on x and y,
# integrator 20/s on z, constant weights elsewhere, lead (0.03 s + 1)/(0.0015 s + 1) on
# every input; plant m = 0.5 kg, J = diag(3.2e-3, 3.2e-3, 5.5e-3), L = 1 m (docs/model.md).
name: circle
controller:
  kind: fslqr
reference:
  kind: circle
  radius: 0.5      # m
  omega: 3.0       # rad/s, the resonators' frequency
  height: 1.0      # m
  center: [0.0, 0.0]
simulation:
  duration: 15.0   # s
  dt: 0.001        # s, fixed-step RK4 (sub-stepped automatically if unstable)
  # metrics are evaluated over the last third of the run unless metrics_from is set
