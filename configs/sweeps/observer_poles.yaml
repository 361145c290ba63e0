# Sweep of the pole observer's eigenvalues under measurement noise (thesis 5.1.2).
#
# The thesis compares two observers, {-1, -2, -5, -12} and {-10, -20, -50, -120}: the fast
# one converges sooner, but with noise on the measured pole offsets a and b its velocity
# estimates are far worse.  This sweep fills in the range between and beyond them, plus
# one set with a complex pair.  The controller uses the true state (feedback: state), so
# the observer's error does not disturb the flight and every point flies the same
# trajectory; compare the observer_rms_error.* columns:
#
#   poledrone sweep configs/sweeps/observer_poles.yaml --rank-by observer_rms_error.va
#
# Add noise seeds for statistics with --grid noise.seed=1,2,3 (a product with the poles).
name: observer_poles
controller:
  kind: fslqr
  feedback: state
observer:
  poles: [-10.0, -20.0, -50.0, -120.0]      # replaced by the grid below
  initial_estimate: {a: 0.05, b: -0.05}     # m: start with an estimation error
noise:
  seed: 1
  signals:                                  # Simulink band-limited white noise, PSD 1e-4,
    a: {psd: 1.0e-4, sample_time: 0.01}     # held 10 ms: std = sqrt(psd / ts) = 0.1 m
    b: {psd: 1.0e-4, sample_time: 0.01}
reference:
  kind: setpoint
  position: [1.0, 1.0, 1.0]                 # m
simulation:
  duration: 10.0                            # s
  dt: 0.001                                 # s
  metrics_from: 2.0                         # s: skip the initial convergence
sweep:
  grid:
    observer.poles:
      - [-1.0, -2.0, -5.0, -12.0]           # the thesis's slow observer
      - [-2.0, -4.0, -10.0, -24.0]
      - [-5.0, -10.0, -25.0, -60.0]
      - [-10.0, -20.0, -50.0, -120.0]       # the thesis's fast observer
      - [-20.0, -40.0, -100.0, -240.0]
      - [[-5.0, 5.0], [-5.0, -5.0], -20.0, -40.0]   # a complex pair at -5 +/- 5j
