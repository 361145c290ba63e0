"""What the commands print: the design's analysis, a run's status and metrics, the margins, JSON.

Plain text, no colour; values for ``--json`` pass through :func:`clean` (strict JSON: NaN and
inf become null).  numpy is imported only by the helpers that read arrays, so ``validate``
imports no numerics.
"""

from __future__ import annotations

import json
import math
import sys


def err(line: str) -> None:
    """One line on stderr."""
    print(line, file=sys.stderr)


def clean(value):
    """JSON-safe: NaN/inf become null, numpy scalars become Python numbers."""
    import numpy as np

    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def _pairs(values) -> list[list[float]]:
    import numpy as np

    return [[float(np.real(v)), float(np.imag(v))] for v in values]


def _fmt_pole(v: complex) -> str:
    return f"{v.real:.6g}" if abs(v.imag) < 1e-12 else f"{v.real:.6g} {'+' if v.imag > 0 else '-'} {abs(v.imag):.6g}j"


# --------------------------------------------------------------------------- design
def design_summary(d) -> dict:
    """The JSON object ``poledrone design --json`` prints."""
    import numpy as np

    out = {
        "kind": d.kind,
        "hover_input": d.linear.u_eq.tolist(),
        "open_loop_poles": _pairs(np.linalg.eigvals(d.linear.A)),
        "controllability": {
            "plant": d.controllability_plant.as_dict(),
            "augmented": d.controllability_augmented.as_dict(),
        },
        "augmented_states": list(d.augmented_states),
        "gain_shape": list(d.K.shape),
        "gain": d.K.tolist(),
        "closed_loop_poles": _pairs(d.closed_loop_poles),
    }
    if d.observer is not None:
        out["observability"] = d.observer.observability.as_dict()
        out["observer_gain"] = d.observer.H.tolist()
        out["observer_poles_requested"] = _pairs(d.observer.requested_poles)
        out["observer_poles"] = _pairs(d.observer.achieved_poles)
    return clean(out)


def print_design(d) -> None:
    """``poledrone design``: linearization, controllability, gain, closed-loop and observer poles."""
    import numpy as np

    lin = d.linear
    ol = np.linalg.eigvals(lin.A)
    print(f"controller: {d.kind}")
    print(f"linearization at hover: A {lin.A.shape}, B {lin.B.shape}, hover thrust {lin.u_eq[0]:.6g} N")
    print(f"  open-loop eigenvalues with Re > 0: {', '.join(_fmt_pole(v) for v in ol if v.real > 1e-9) or 'none'}")
    for label, rep in (("plant (A, B)", d.controllability_plant), ("augmented (A_a, B_a)", d.controllability_augmented)):
        verdict = "controllable" if rep.full else "NOT controllable"
        print(f"controllability {label}: rank {rep.rank} of {rep.n} ({verdict}), PBH margin {rep.margin:.3g} "
              f"at {_fmt_pole(rep.weakest_mode)}")
    print(f"gain K: {d.K.shape[0]} x {d.K.shape[1]} over states {', '.join(d.augmented_states)}")
    print(f"closed-loop eigenvalues ({len(d.closed_loop_poles)}, slowest first):")
    for v in d.closed_loop_poles:
        print(f"  {_fmt_pole(v)}")
    if d.observer is not None:
        obs = d.observer
        rep = obs.observability
        print(f"observability (A_p, C_p): rank {rep.rank} of {rep.n}, PBH margin {rep.margin:.3g}")
        print("observer gain H (rows a, va, b, vb; columns a, b):")
        for row in obs.H:
            print("  " + "  ".join(f"{v:12.6g}" for v in row))
        print("observer poles requested -> achieved:")
        for req, ach in zip(obs.requested_poles, obs.achieved_poles):
            print(f"  {_fmt_pole(req)} -> {_fmt_pole(ach)}")


# --------------------------------------------------------------------------- run
def print_metrics(metrics: dict) -> None:
    """One ``  name  value`` line per metric, names aligned."""
    width = max(len(k) for k in metrics)
    for key, value in metrics.items():
        shown = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"  {key:<{width}}  {shown}")


def status_line(status: str, message: str) -> str:
    """``completed 15 s``, not ``completed (completed 15 s)``: the status once."""
    if message.split(" ", 1)[0] == status.split("_", 1)[0]:
        return message
    return f"{status} ({message})" if message else status


def print_run(outcome, *, json_out: bool) -> None:
    """``poledrone run``: the metrics as one JSON object, or the status, the file and the metrics."""
    metrics = outcome.metrics.flat()
    if json_out:
        print(json.dumps(clean(outcome.metrics.as_dict())))
    else:
        print(f"{outcome.config.name}: {status_line(outcome.result.status, outcome.result.message)}")
        print(f"wrote {outcome.path}")
        print_metrics(metrics)


# --------------------------------------------------------------------------- robustness
def print_margins(designs) -> None:
    """``poledrone robustness`` without ``--json`` or ``--out``: one line of margins per design."""
    for r in designs:
        m = r.summary()["margins"]
        print(f"{r.name}: delay margin {m['delay_s'] * 1e3:.4g} ms, motor-lag margin {m['motor_lag_s'] * 1e3:.4g} ms, "
              f"max sample time {m['max_sample_time_s'] * 1e3:.4g} ms, disk (all loops) phase "
              f"{m['disk']['all_loops']['phase_deg']:.3g} deg")
