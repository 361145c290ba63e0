#!/usr/bin/env bash
# Regenerate the README's figures (results/figures/*.png) from the thesis configs in configs/.
#
#   bash results/figures/make_figures.sh          # from anywhere; needs `poledrone` on PATH
#
# Runs go to a temporary folder (deleted at the end); only the figures the README shows are
# kept.  The figures are deterministic: the same code and configs give the same bytes.
set -euo pipefail
cd "$(dirname "$0")/../.."
FIG=results/figures
RUNS=$(mktemp -d)
trap 'rm -rf "$RUNS"' EXIT

run() {  # run CONFIG: simulate configs/CONFIG.yaml into $RUNS/CONFIG.h5
    poledrone run "configs/$1.yaml" --out "$RUNS/$1.h5" > /dev/null
}

# FS-LQR on the circle (thesis Figs 5.14, 5.17 and the aerial view 4.14)
run circle
poledrone plot "$RUNS/circle.h5" --out "$RUNS" > /dev/null
cp "$RUNS/circle_topview.png" "$RUNS/circle_xy.png" "$RUNS/circle_pole.png" "$FIG/"

# set-point flight to (1, 1, 1) m (thesis Fig. 5.10)
run setpoint
poledrone plot "$RUNS/setpoint.h5" --out "$RUNS" > /dev/null
cp "$RUNS/setpoint_xy.png" "$FIG/"

# observer 1 {-1,-2,-5,-12} against observer 2 {-10,-20,-50,-120}, without and with
# measurement noise on a and b (thesis Figs 5.2-5.3 and 5.4-5.5)
for noise in "" _noisy; do
    run "observer_slow$noise"
    run "observer_fast$noise"
    poledrone plot "$RUNS/observer_slow$noise.h5" "$RUNS/observer_fast$noise.h5" --compare-observers \
        --label "observer 1 {-1, -2, -5, -12}" --label "observer 2 {-10, -20, -50, -120}" --out "$FIG"
done

# Bode diagrams of the FS-LQR weights (thesis Figs 4.15-4.22)
poledrone plot-weights configs/circle.yaml --out "$FIG"
