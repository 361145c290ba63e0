# As observer_slow.yaml, with measurement noise on a and b (thesis section 5.1.2).
# "Noise power 0.0001" is Simulink's band-limited white noise: a PSD height, so each
# held sample has variance psd / sample_time (docs/model.md).  The thesis does not give the
# block's sample time; we take 10 ms (std 0.1 m).  The noise reaches only the observer.
name: observer_slow_noisy
controller:
  kind: fslqr
  feedback: state
observer:
  poles: [-1.0, -2.0, -5.0, -12.0]
  initial_estimate: {a: 0.05, b: -0.05}
noise:
  seed: 1
  signals:
    a: {psd: 1.0e-4, sample_time: 0.01}
    b: {psd: 1.0e-4, sample_time: 0.01}
reference:
  kind: setpoint
  position: [1.0, 1.0, 1.0]
simulation:
  duration: 10.0
  dt: 0.001
  metrics_from: 2.0
