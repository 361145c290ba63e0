# Retuning the FS-LQR for latency: the body-rate weights wx, wy, wz (the thesis: 50 each).
#
# The thesis design loses stability at 1.66 ms of input delay (poledrone robustness
# configs/circle.yaml); its delay crossover, 861 rad/s, is set by the roll and pitch torque
# loops, whose bandwidth the body-rate weights drive.  This sweep moves the three rate weights
# together (zip) over 12 values and records each design's delay and motor-lag margins
# (--margins) beside its circle metrics:
#
#   poledrone sweep configs/sweeps/retune_latency.yaml --margins --rank-by delay_margin_s
#
# configs/circle_retuned.yaml is the point with the largest delay margin among those that track
# the circle at least as well as the thesis design (rms_position_error_m <= the thesis's).
name: retune_latency
controller:
  kind: fslqr
reference:
  kind: circle
simulation:
  duration: 15.0
  dt: 0.001
sweep:
  zip: true
  grid:
    controller.state_weights.wx: [0.5, 1, 1.5, 2, 3, 5, 7, 10, 15, 20, 30, 50]
    controller.state_weights.wy: [0.5, 1, 1.5, 2, 3, 5, 7, 10, 15, 20, 30, 50]
    controller.state_weights.wz: [0.5, 1, 1.5, 2, 3, 5, 7, 10, 15, 20, 30, 50]
