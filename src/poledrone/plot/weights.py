"""Bode diagrams of the FS-LQR's configured weights (thesis Figs 4.15–4.22).

One panel (magnitude over phase) per *distinct* filter: states or inputs with the same
weight share a panel, titled with the thesis's names (``P_q1 = P_q3 (x, y)``) and the
transfer function.  The curves are ``Filter.frequency_response`` of the very realization
the design uses (:func:`poledrone.shaping.weight_filter`), so the figure shows what is
simulated.  A plain LQR has no frequency-dependent weights: its figure is a bar chart of
the constant diagonals of Q and R, titled to say so.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..config.controller import FSLQRConfig
from ..config.schema import ExperimentConfig
from ..model.names import INPUT_NAMES, INPUT_UNITS, STATE_NAMES, STATE_UNITS
from .figures import check_format, new_figure, save_figures, style
from ..control.shaping import Filter, weight_filter


def describe(weight) -> str:
    """A weight as a formula: ``500/(s² + 9)``, ``20/s``, ``(0.03 s + 1)/(0.0015 s + 1)``, ``70``."""
    if isinstance(weight, float | int):
        return f"{weight:g}"
    kind = next(iter(type(weight).model_fields))
    p = getattr(weight, kind)
    if kind == "resonator":
        return f"{p.gain:g}/(s² + {p.omega ** 2:g})"
    if kind == "integrator":
        return f"{p.gain:g}/s"
    if kind == "resonator_integrator":
        return f"{p.gain:g}/(s² + {p.omega ** 2:g}) + {p.integral_gain:g}/s"
    if kind == "lead":
        return f"({p.zero_tau:g} s + 1)/({p.pole_tau:g} s + 1)"
    if kind == "tf":
        return f"({_poly(p.num)})/({_poly(p.den)})"
    return repr(weight)


def _poly(coeffs) -> str:
    n = len(coeffs) - 1
    terms = [f"{c:g}" + ("" if n - k == 0 else " s" if n - k == 1 else f" s^{n - k}")
             for k, c in enumerate(coeffs) if c != 0]
    return " + ".join(terms) or "0"


def _key(weight) -> str:
    return f"{weight!r}" if isinstance(weight, float | int) else weight.model_dump_json()


def distinct_filters(controller: FSLQRConfig) -> list[dict]:
    """Group identical weights: ``[{kind, names, thesis, formula, filter}]``, states first."""
    groups: list[dict] = []
    for kind, names, weights, letter in (("state", STATE_NAMES, controller.state_weights, "q"),
                                         ("input", INPUT_NAMES, controller.input_weights, "r")):
        seen: dict[str, dict] = {}
        for i, name in enumerate(names):
            w = weights[name]
            g = seen.get(_key(w))
            if g is None:
                g = seen[_key(w)] = {"kind": kind, "names": [], "thesis": [], "formula": describe(w),
                                     "filter": weight_filter(w, name=name)}
                groups.append(g)
            g["names"].append(name)
            g["thesis"].append(f"P_{letter}{i + 1}")
    return groups


def frequency_grid(filters: list[Filter], *, points: int = 1201) -> np.ndarray:
    """rad/s, log-spaced a decade beyond the filters' poles and zeros, never on a pole."""
    from scipy.signal import ss2tf

    freqs = []
    for f in filters:
        if not f.order:
            continue
        num, den = ss2tf(f.A, f.B, f.C, np.array([[f.D]]))
        for r in (*np.roots(np.trim_zeros(num[0], "f") if np.any(num[0]) else [1.0]), *np.roots(den)):
            if abs(r) > 1e-12:
                freqs.append(abs(r))
    lo, hi = (min(freqs), max(freqs)) if freqs else (1.0, 1.0)
    lo = 10.0 ** max(-4, math.floor(math.log10(lo)) - 1)
    hi = 10.0 ** min(7, math.ceil(math.log10(hi)) + 1)
    omega = np.geomspace(lo, hi, points)
    poles = np.concatenate([np.linalg.eigvals(f.A) for f in filters if f.order] or [np.zeros(0)])
    for p in poles:  # nudge a grid point that lands on an imaginary-axis pole
        hit = np.abs(1j * omega - p) < 1e-9 * max(1.0, abs(p))
        omega[hit] *= 1.0 + 1e-6
    return omega


def bode(f: Filter, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Magnitude (dB) of ``f.frequency_response(omega)`` and unwrapped phase (deg).

    The phase is taken just right of the imaginary axis (s = δ + jω, δ = 1e-9 ω), so a
    filter with poles on the axis (resonator, integrator) gets the conventional lag,
    -180° past a resonance, instead of the ±180° ambiguity of a negative real number.
    """
    resp = f.frequency_response(omega)
    with np.errstate(divide="ignore"):
        mag = 20.0 * np.log10(np.abs(resp))
    shifted = np.full(omega.shape, f.D, dtype=complex)
    if f.order:
        eye = np.eye(f.order)
        for k, w in enumerate(omega):
            s = 1e-9 * w + 1j * w
            shifted[k] += (f.C @ np.linalg.solve(s * eye - f.A, f.B)).item()
    return mag, np.degrees(np.unwrap(np.angle(shifted)))


def weight_figures(config: ExperimentConfig) -> dict:
    """``{"weights": Figure}``: Bode panels (FS-LQR) or the constant Q, R bars (plain LQR)."""
    with style():
        if isinstance(config.controller, FSLQRConfig):
            return {"weights": _bode_figure(config)}
        return {"weights": _lqr_figure(config)}


def _bode_figure(config: ExperimentConfig):
    groups = distinct_filters(config.controller)
    omega = frequency_grid([g["filter"] for g in groups])
    ncols = 2 if len(groups) > 1 else 1
    nrows = math.ceil(len(groups) / ncols)
    fig = new_figure(figsize=(5.5 * ncols, 3.6 * nrows))
    grid = fig.add_gridspec(nrows, ncols)
    for k, g in enumerate(groups):
        inner = grid[k // ncols, k % ncols].subgridspec(2, 1, hspace=0.05)
        ax_m = fig.add_subplot(inner[0])
        ax_p = fig.add_subplot(inner[1], sharex=ax_m)
        tag = "+".join(g["names"])
        ax_m.set_gid(f"magnitude:{tag}")
        ax_p.set_gid(f"phase:{tag}")
        mag, phase = bode(g["filter"], omega)
        (lm,) = ax_m.semilogx(omega, mag, color="C0" if g["kind"] == "state" else "C1")
        lm.set_gid("magnitude")
        (lp,) = ax_p.semilogx(omega, phase, color="C0" if g["kind"] == "state" else "C1")
        lp.set_gid("phase")
        ax_m.set_title(f"{' = '.join(g['thesis'])}\n{', '.join(g['names'])}: {g['formula']}", fontsize="small")
        ax_m.set_ylabel("magnitude [dB]")
        ax_p.set_ylabel("phase [deg]")
        ax_p.set_xlabel("frequency ω [rad/s]")
        ax_m.tick_params(labelbottom=False)
        for ax in (ax_m, ax_p):
            ax.grid(True, alpha=0.3)
            ax.minorticks_off()  # 12 log axes' minor ticks cost seconds per save
    fig.suptitle(f"{config.name}: FS-LQR weights, {len(groups)} distinct filters (cf. thesis Figs 4.15–4.22)",
                 fontsize="medium")
    return fig


def _lqr_figure(config: ExperimentConfig):
    c = config.controller
    fig = new_figure(figsize=(9.0, 5.5))
    ax_q, ax_r = fig.subplots(2, 1, height_ratios=(2, 1))
    for ax, names, values, units, gid, sym in (
        (ax_q, STATE_NAMES, [c.q[s] for s in STATE_NAMES], STATE_UNITS, "Q", "q"),
        (ax_r, INPUT_NAMES, [c.r[u] for u in INPUT_NAMES], INPUT_UNITS, "R", "r"),
    ):
        bars = ax.bar(range(len(names)), values, color="C0" if gid == "Q" else "C1")
        for bar in bars:
            bar.set_gid(gid)
        ax.set_xticks(range(len(names)), [f"{n}\n[{u}]" for n, u in zip(names, units)], fontsize="small")
        if all(v > 0 for v in values):
            ax.set_yscale("log")
        ax.set_ylabel(f"{gid} diagonal {sym}ᵢ [1/unit²]")
        ax.grid(True, axis="y", alpha=0.3)
    ax_r.set_xlabel("input [unit]")
    ax_q.set_xlabel("state [unit]")
    fig.suptitle(f"{config.name}: plain LQR — constant weights Q = diag(q), R = diag(r); "
                 "no frequency-shaped filters to draw", fontsize="medium")
    return fig


def plot_weights(config: ExperimentConfig, *, out_dir: str | Path, fmt: str = "png") -> list[Path]:
    """Write ``<out_dir>/<config.name>_weights.<fmt>``; returns the written paths."""
    check_format(fmt)
    return save_figures(weight_figures(config), out_dir=out_dir, stem=config.name, fmt=fmt)
