"""The thesis circle under each reality effect alone: a markdown table of measured metrics.

Run from the repository root:

    python results/reality/make_table.py                    # print the table
    python results/reality/make_table.py --readme README.md # also replace the table in README.md

Each row is one config of configs/reality/ (the thesis circle, configs/circle.yaml, with one
effect switched on), flown by ``poledrone.experiment.run_experiment`` exactly as ``poledrone run``
does.  The numbers are measured, never typed: README's table is this script's output.

Every row and every step of the latency and sample-time scans is flown again with the plant's
mass changed by each of :data:`PERTURBATIONS` (relative; a config without a design plant is
designed on the changed mass too).  A number that changes under a change
of the last bits is not a property of the design but of the rounding (a loop that diverges, rotors
chattering at a bound): the table says which cells stay the same to the digits shown, and the
notes give the range of those that do not.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from poledrone.model.names import IDX

ROOT = Path(__file__).resolve().parents[2]
BEGIN, END = "<!-- reality-table: begin (results/reality/make_table.py) -->", "<!-- reality-table: end -->"
ROWS = (  # (effect, config relative to the repository root)
    ("none (the thesis)", "configs/circle.yaml"),
    ("Hummingbird rotors (12.5 N max, 5 ms lag)", "configs/reality/circle_rotors.yaml"),
    ("10 ms latency", "configs/reality/circle_delay_10ms.yaml"),
    ("500 Hz digital controller", "configs/reality/circle_500hz.yaml"),
    ("0.5 N constant wind along x", "configs/reality/circle_wind.yaml"),
    ("0.5 N wind, double filter 500/(s²+9) + 20/s on x, y", "configs/reality/circle_wind_double_filter.yaml"),
    ("gusts 0.2 N (0.1 N in z), 0.5 s", "configs/reality/circle_gusts.yaml"),
    ("0.1 N s push on the drone at 5 s", "configs/reality/circle_push.yaml"),
    ("0.1 kg uniform-rod pole, designed on it", "configs/reality/circle_pole_100g.yaml"),
    ("0.1 kg uniform-rod pole, designed massless", "configs/reality/circle_pole_100g_light_design.yaml"),
    ("Hummingbird vehicle (its inertia and rotors)", "configs/reality/hummingbird.yaml"),
    ("Crazyflie 2.0 vehicle (its inertia and rotors)", "configs/reality/crazyflie.yaml"),
    ("all of rotors, 10 ms, 500 Hz, wind, 0.1 kg pole", "configs/reality/circle_reality.yaml"),
)


PERTURBATIONS = (1e-15, -1e-15, 1e-12, -1e-12, 1e-9, -1e-9)  # relative changes of plant.mass


def _flights(path: Path, overrides: tuple[str, ...] = ()) -> list:
    """The outcome of ``path`` (with ``overrides``), then of each mass perturbation of it."""
    from poledrone.config.loader import load_config
    from poledrone.experiment import run_experiment

    config = load_config(path, overrides=overrides)
    masses = [repr(config.plant.mass * (1.0 + eps)) for eps in PERTURBATIONS]
    return [run_experiment(config, write=False)] + [
        run_experiment(load_config(path, overrides=(*overrides, f"plant.mass={m}")), write=False) for m in masses]


def _fmt(value, spec: str) -> str:
    if value is None:
        return "—"
    if isinstance(value, float) and not math.isfinite(value):
        return "n/a"
    return format(value, spec)


def table(notes: list[str]) -> str:
    """Run every row and return the markdown table; facts behind the sentences go to ``notes``."""
    from poledrone.control.design import DesignError
    from poledrone.sim.simulate import SimulationError

    lines = ["| effect | config | status | end s | radius error % | mean offset x, y m | max pole tilt deg "
             "| max tilt deg | peak rotor thrust N | rotor commands N | saturation fraction | the same with the "
             "mass changed by up to 1e-9 |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for effect, rel in ROWS:
        try:
            flights = _flights(ROOT / rel)
        except (DesignError, SimulationError) as exc:
            lines.append(f"| {effect} | `{rel}` | {type(exc).__name__}: {exc} | | | | | | | | | |")
            continue
        cells = [_cells(outcome) for outcome in flights]
        shown = cells[0]
        varying = [name for name in shown if len({c[name] for c in cells}) > 1]
        r = flights[0].result
        if r.rotor_command is not None:
            lo, hi = r.rotor_bounds
            at = np.any((r.rotor_command <= lo) | (r.rotor_command >= hi), axis=1)
            last = f"the last at t = {r.time[at][-1]:.3f} s" if at.any() else "none"
            lasts = [_last_at_bound(o.result) for o in flights]
            if len(set(lasts)) > 1:
                times = sorted(lasts, key=lambda v: math.inf if v == "none" else float(v))
                last += f" (from {times[0]} to {times[-1]} s over the {len(lasts)} flights)"
            notes.append(f"- {effect}: samples with a rotor command at a bound ({lo:g} or {hi:g} N): "
                         f"{int(at.sum())} of {at.size}, {last}; {r.message}")
        elif flights[0].metrics.status != "completed":
            notes.append(f"- {effect}: {r.message}")
        if varying:
            spread = "; ".join(f"{name} {_spread([c[name] for c in cells])}" for name in varying)
            notes.append(f"- {effect}, flown with the mass changed by each of {_eps()}: {spread}")
        lines.append(f"| {effect} | `{rel}` | " + " | ".join(shown.values())
                     + f" | {'yes' if not varying else 'no: ' + ', '.join(varying)} |")
    return "\n".join(lines)


def _cells(outcome) -> dict[str, str]:
    """A flight's table cells, as shown (the digits a reader sees)."""
    m, r = outcome.metrics, outcome.result
    win = r.time >= outcome.config.simulation.window_start - 1e-12
    if m.status == "completed":
        off = np.mean(r.states[win][:, [IDX["x"], IDX["y"]]] - r.reference[win, :2], axis=0)
        offset = f"{off[0]:+.3f}, {off[1]:+.3f}"
    else:
        offset = "n/a"
    commands = "—" if r.rotor_command is None else f"{np.min(r.rotor_command):.3g} to {np.max(r.rotor_command):.3g}"
    return {"status": m.status, "end s": _fmt(m.end_time_s, ".3f"), "radius error": _fmt(m.radius_error_pct, ".2f"),
            "offset": offset, "pole tilt": _fmt(m.max_pole_tilt_deg, ".2f"), "tilt": _fmt(m.max_tilt_deg, ".2f"),
            "peak rotor thrust": _fmt(m.max_rotor_thrust_N, ".3f"), "rotor commands": commands,
            "saturation fraction": _fmt(m.saturation_fraction, ".4f")}


def _last_at_bound(r) -> str:
    """When a rotor command was last at a bound (s, as shown), or 'none'."""
    lo, hi = r.rotor_bounds
    at = np.any((r.rotor_command <= lo) | (r.rotor_command >= hi), axis=1)
    return f"{r.time[at][-1]:.3f}" if at.any() else "none"


def _eps() -> str:
    return ", ".join(f"{eps:+.0e}" for eps in PERTURBATIONS)


def _spread(values: list[str]) -> str:
    """The nominal value, then what the perturbed flights gave: a range of numbers, or counts of words."""
    try:
        numbers = [float(v) for v in values]
    except ValueError:
        counts = {v: values.count(v) for v in dict.fromkeys(values)}
        return f"{values[0]} (" + ", ".join(f"{v} {n} of {len(values)}" for v, n in counts.items()) + ")"
    lo, hi = min(range(len(values)), key=numbers.__getitem__), max(range(len(values)), key=numbers.__getitem__)
    return f"{values[0]} (from {values[lo]} to {values[hi]})"


def delay_margin() -> tuple[float, float]:
    """The thesis design's delay margin at the plant input: the smallest uniform delay d (s) that
    puts an eigenvalue of the loop gain K(jw) G(jw) e^{-jwd} on 1, and its frequency (rad/s)."""
    from poledrone.config.loader import load_config
    from poledrone.control.design import design

    d = design(load_config(ROOT / "configs/circle.yaml"))
    A, B = d.linear.A, d.linear.B
    Ac, Bc, Cc, Dc = d.controller_ss()
    best = (math.inf, math.nan)
    w_grid = np.logspace(-1, 4, 20001)
    mags = []
    for w in w_grid:
        G = np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B)
        K = Cc @ np.linalg.solve(1j * w * np.eye(Ac.shape[0]) - Ac, Bc) + Dc
        mags.append(np.linalg.eigvals(K @ G))
    for k in range(len(w_grid) - 1):
        for mu in mags[k + 1]:
            if np.any((np.abs(mags[k]) - 1.0) * (abs(mu) - 1.0) <= 0) and abs(abs(mu) - 1.0) < 0.02:
                delay = (np.angle(mu) % (2 * np.pi)) / w_grid[k + 1]
                if delay < best[0]:
                    best = (delay, w_grid[k + 1])
    return best


def scans() -> list[str]:
    """The largest latency and sample time (whole ms) with which the thesis circle still completes."""
    from poledrone.config.loader import load_config
    from poledrone.experiment import run_experiment

    out = []
    for key, label in (("controller.delay", "latency"), ("controller.sample_time", "sample time")):
        flown = []
        for ms in range(1, 11):
            statuses = [o.metrics.status for o in _flights(ROOT / "configs/circle.yaml", (f"{key}={ms / 1000}",))]
            kinds = list(dict.fromkeys(statuses))
            flown.append(f"{ms} ms {statuses[0]}" if len(kinds) == 1 else
                         f"{ms} ms {statuses[0]} ({', '.join(f'{k} {statuses.count(k)}' for k in kinds)} of {len(statuses)})")
        out.append(f"- {label} ({key}), each flown also with the mass changed by each of {_eps()}: " + ", ".join(flown))
    return out


def facts() -> list[str]:
    """Measured facts behind the table's sentences: the delay margin and the latency/sample-time scans."""
    delay, w = delay_margin()
    lines = [f"- delay margin of the thesis design (linearized loop, broken at the four plant inputs): "
             f"{1000 * delay:.2f} ms, at {w:.0f} rad/s"]
    return lines + scans()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--readme", type=Path, help="replace the table between the reality-table markers of this file")
    args = p.parse_args(argv)
    notes: list[str] = []
    text = table(notes) + "\n\n" + "\n".join(notes + facts())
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
