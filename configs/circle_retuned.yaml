# The thesis circle with the FS-LQR retuned for latency (poledrone's own sweep found it:
# configs/sweeps/retune_latency.yaml, `poledrone sweep ... --margins --rank-by delay_margin_s`).
#
# Only the body-rate weights change, 50 -> 1.5 on wx, wy, wz: of the 12 weights swept, the one
# with the largest delay margin (7.28 ms against the thesis's 1.66 ms) among those that track
# the circle at least as well as the thesis design (rms error 2.6 mm against 48 mm). The price is
# motor lag: its margin falls from 44 ms to 11.9 ms (`poledrone robustness` reports both).
name: circle_retuned
controller:
  kind: fslqr
  state_weights:
    wx: 1.5
    wy: 1.5
    wz: 1.5
reference:
  kind: circle
  radius: 0.5
  omega: 3.0
  height: 1.0
simulation:
  duration: 15.0
  dt: 0.001
