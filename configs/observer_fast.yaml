# Pole observer, observer 2, polynomial (4.18): eig(A_p + H C_p) = [-10.0, -20.0, -50.0, -120.0]
# (thesis sections 4.3 and 5.1.1), set-point flight to (1, 1, 1) m without noise.
# The controller uses the true state (feedback: state), as in the thesis; the observer
# runs alongside on the measured a, b and roll, pitch, and starts 5 cm off on a and b so
# that its convergence shows.
name: observer_fast
controller:
  kind: fslqr
  feedback: state
observer:
  poles: [-10.0, -20.0, -50.0, -120.0]
  initial_estimate: {a: 0.05, b: -0.05}   # m
reference:
  kind: setpoint
  position: [1.0, 1.0, 1.0]
simulation:
  duration: 10.0
  dt: 0.001
  metrics_from: 2.0    # s: observer error after the initial transient
