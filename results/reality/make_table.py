"""The thesis circle under each reality effect alone: a markdown table of measured metrics.

Run from the repository root:

    python results/reality/make_table.py                    # print the table
    python results/reality/make_table.py --readme README.md # also replace the table in README.md

Each row is one config of configs/reality/ (the thesis circle, configs/circle.yaml, with one
effect switched on), flown by ``poledrone.experiment.run_experiment`` exactly as ``poledrone run``
does.  The numbers are measured, never typed: README's table is this script's output.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BEGIN, END = "<!-- reality-table: begin (results/reality/make_table.py) -->", "<!-- reality-table: end -->"
ROWS = (  # (effect, config relative to the repository root)
    ("none (the thesis)", "configs/circle.yaml"),
    ("Hummingbird rotors (12.5 N max, 5 ms lag)", "configs/reality/circle_rotors.yaml"),
    ("10 ms latency", "configs/reality/circle_delay_10ms.yaml"),
    ("500 Hz digital controller", "configs/reality/circle_500hz.yaml"),
    ("0.5 N constant wind along x", "configs/reality/circle_wind.yaml"),
    ("gusts 0.2 N (0.1 N in z), 0.5 s", "configs/reality/circle_gusts.yaml"),
    ("0.1 N s push on the drone at 5 s", "configs/reality/circle_push.yaml"),
    ("0.1 kg uniform-rod pole, designed on it", "configs/reality/circle_pole_100g.yaml"),
    ("0.1 kg uniform-rod pole, designed massless", "configs/reality/circle_pole_100g_light_design.yaml"),
    ("Hummingbird vehicle (its inertia and rotors)", "configs/reality/hummingbird.yaml"),
    ("Crazyflie 2.0 vehicle (its inertia and rotors)", "configs/reality/crazyflie.yaml"),
    ("all of rotors, 10 ms, 500 Hz, wind, 0.1 kg pole", "configs/reality/circle_reality.yaml"),
)


def _fmt(value, spec: str) -> str:
    if value is None:
        return "—"
    if isinstance(value, float) and not math.isfinite(value):
        return "n/a"
    return format(value, spec)


def table() -> str:
    """Run every row and return the markdown table."""
    from poledrone.config.loader import load_config
    from poledrone.control.design import DesignError
    from poledrone.experiment import run_experiment
    from poledrone.sim.simulate import SimulationError

    lines = ["| effect | config | status | end s | radius error % | rms position error m | max pole tilt deg "
             "| max tilt deg | peak rotor thrust N | saturation fraction |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for effect, rel in ROWS:
        config = load_config(ROOT / rel)
        try:
            m = run_experiment(config, write=False).metrics
        except (DesignError, SimulationError) as exc:
            lines.append(f"| {effect} | `{rel}` | {type(exc).__name__}: {exc} | | | | | | | |")
            continue
        lines.append(
            f"| {effect} | `{rel}` | {m.status} | {_fmt(m.end_time_s, '.3f')} | {_fmt(m.radius_error_pct, '.2f')} "
            f"| {_fmt(m.rms_position_error_m, '.4f')} | {_fmt(m.max_pole_tilt_deg, '.2f')} "
            f"| {_fmt(m.max_tilt_deg, '.2f')} | {_fmt(m.max_rotor_thrust_N, '.3f')} "
            f"| {_fmt(m.saturation_fraction, '.4f')} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--readme", type=Path, help="replace the table between the reality-table markers of this file")
    args = p.parse_args(argv)
    text = table()
    print(text)
    if args.readme:
        readme = args.readme.read_text()
        if BEGIN not in readme or END not in readme:
            print(f"error: {args.readme} has no reality-table markers", file=sys.stderr)
            return 2
        head, rest = readme.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        args.readme.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
