# The thesis circle with a digital controller at 500 Hz: its filters discretized exactly
# (zero-order hold), the command held between samples.
name: circle_500hz
reference: {kind: circle}
controller:
  kind: fslqr
  sample_time: 0.002   # s, a whole number of simulation.dt steps
