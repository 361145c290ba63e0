# Retuning the FS-LQR for latency: the body-rate weights wx, wy, wz (the thesis: 50 each).
#
# The thesis design loses stability at 1.66 ms of input delay (poledrone robustness
# configs/circle.yaml); its delay crossover, 861 rad/s, is set by the roll and pitch torque
# loops, whose bandwidth the body-rate weights drive.  This sweep moves the three rate weights
# together (zip) over 16 values and records each design's delay and motor-lag margins
# (--margins) beside its circle metrics:
#
#   poledrone sweep configs/sweeps/retune_latency.yaml --margins --rank-by delay_margin_s
#
# The points fly on AscTec Hummingbird rotors (12.5 N per rotor, 5 ms lag), so a design whose
# first seconds saturate the rotors shows it in its status. configs/circle_retuned.yaml is the
# point with the largest delay margin among those that complete with saturation_fraction < 0.005
# and track the circle at least as well as the thesis design does on the same rotors
# (rms_position_error_m <= the row wx = 50).
name: retune_latency
controller:
  kind: fslqr
actuators:
  kind: rotors
  time_constant: 0.005
reference:
  kind: circle
simulation:
  duration: 15.0
  dt: 0.001
sweep:
  zip: true
  grid:
    controller.state_weights.wx: [0.5, 1, 1.5, 2, 3, 4, 5, 6, 7, 8, 10, 12, 15, 20, 30, 50]
    controller.state_weights.wy: [0.5, 1, 1.5, 2, 3, 4, 5, 6, 7, 8, 10, 12, 15, 20, 30, 50]
    controller.state_weights.wz: [0.5, 1, 1.5, 2, 3, 4, 5, 6, 7, 8, 10, 12, 15, 20, 30, 50]
