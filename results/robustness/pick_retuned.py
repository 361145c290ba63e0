"""Pick the retuned FS-LQR from the retune sweep's table, by the rule configs/circle_retuned.yaml states.

    poledrone sweep configs/sweeps/retune_latency.yaml --margins --rank-by delay_margin_s
    python results/robustness/pick_retuned.py results/sweeps/retune_latency/metrics.csv

The rule: among the points that completed on the Hummingbird rotors, with a rotor command at a
bound less than ``MAX_SATURATION`` of the time, and that track the circle at least as well as the
thesis weight (``THESIS_WEIGHT``) does on the same rotors, the largest ``delay_margin_s``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from poledrone.results.table import read_rows

KEY = "controller.state_weights.wx"
THESIS_WEIGHT = 50.0
MAX_SATURATION = 0.005


def pick(table: Path) -> dict[str, str]:
    _, rows = read_rows(table)
    thesis = next(r for r in rows if float(r[KEY]) == THESIS_WEIGHT)
    ok = [r for r in rows if r["status"] == "completed" and float(r["saturation_fraction"]) < MAX_SATURATION
          and float(r["rms_position_error_m"]) <= float(thesis["rms_position_error_m"])]
    return max(ok, key=lambda r: float(r["delay_margin_s"]))


def main(argv: list[str]) -> int:
    table = Path(argv[0] if argv else "results/sweeps/retune_latency/metrics.csv")
    best = pick(table)
    print(f"{KEY} = {best[KEY]}: delay margin {float(best['delay_margin_s']) * 1e3:.3g} ms, motor-lag margin "
          f"{float(best['motor_lag_margin_s']) * 1e3:.3g} ms, rms error {float(best['rms_position_error_m']) * 1e3:.2g} mm, "
          f"rotors at a bound {100 * float(best['saturation_fraction']):.2g} % of the time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
