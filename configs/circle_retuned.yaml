# The thesis circle with the FS-LQR retuned for latency, found with poledrone's own sweep:
#
#   poledrone sweep configs/sweeps/retune_latency.yaml --margins --rank-by delay_margin_s
#
# which flies 16 body-rate weights (wx = wy = wz) on AscTec Hummingbird rotors and records each
# design's delay margin. The rule: the largest delay margin among the points that complete on
# those rotors with them at a bound less than 0.5 % of the time (a design that saturates its rotors
# stands at a cliff: weights of 1.5 and below drop the pole within 0.6 s) and track the circle at
# least as well as the thesis design (rms error <= its 48 mm). That is 3 (the thesis: 50): delay
# margin 6.82 ms against 1.66 ms, rms error 2.7 mm, rotors at a bound 0.19 % of the time. The price
# is motor lag: its margin falls from 44 ms to 16 ms (`poledrone robustness` reports both).
name: circle_retuned
controller:
  kind: fslqr
  state_weights:
    wx: 3.0
    wy: 3.0
    wz: 3.0
reference:
  kind: circle
  radius: 0.5
  omega: 3.0
  height: 1.0
simulation:
  duration: 15.0
  dt: 0.001
