"""Balanced disk margins at the plant input: loop at a time and all loops at once.

python-control's ``disk_margins`` does the work (a mu upper bound through slycot for the
multivariable case, so the all-loops margin is guaranteed, possibly conservative).  The loop
closes with ``u = +L u`` (:mod:`poledrone.control.loop`); python-control assumes negative
feedback, so it is given ``-L``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .loop import frequency_grid, open_loop


@dataclass(frozen=True)
class DiskMargin:
    """Balanced (skew 0) disk margin of one loop, or of all loops at once.

    Attributes
    ----------
    loop : input index broken (others closed), or 'all'
    alpha : disk size (dimensionless), min over w of 1 / mu((S - T) / 2) (SISO: 1 / |(S - T) / 2|);
        at most 2 here since L is strictly proper (|S - T| -> 1 as w -> inf)
    omega : rad/s — frequency of the minimum
    gain_range : (low, high) — simultaneous gain factors tolerated, (2 - a)/(2 + a), (2 + a)/(2 - a)
    gain_db : dB — min(-20 log10 low, 20 log10 high)
    phase_deg : deg — phase tolerated, 2 atan(alpha / 2) (90 at alpha >= 2, as python-control)
    method : text
    """

    loop: object
    alpha: float
    omega: float
    gain_range: tuple
    gain_db: float
    phase_deg: float
    method: str


def _disk_from_alpha(a: float) -> tuple[tuple, float, float]:
    lo = (2 - a) / (2 + a)
    hi = (2 + a) / (2 - a) if a < 2 else math.inf
    db = 20 * math.log10(hi) if a < 2 else math.inf
    pm = math.degrees(2 * math.atan(a / 2)) if a < 2 else 90.0  # as control.disk_margins: 90 at a >= 2
    return (lo, hi), db, pm


def _disk(L, omega: np.ndarray, loop) -> DiskMargin:
    """Disk margin of the negative-feedback loop ``L`` (a ``control.StateSpace``) on the grid, refined around the minimum."""
    import control

    def dm(w):
        return np.atleast_1d(control.disk_margins(L, np.atleast_1d(w), skew=0.0, returnall=True)[0])

    alphas = dm(omega)
    i = int(np.argmin(alphas))
    lo, hi = omega[max(i - 1, 0)], omega[min(i + 1, len(omega) - 1)]
    fine = np.geomspace(lo, hi, 201)
    a_fine = dm(fine)
    j = int(np.argmin(a_fine))
    a, w = (a_fine[j], fine[j]) if a_fine[j] < alphas[i] else (alphas[i], omega[i])
    rng, db, pm = _disk_from_alpha(float(a))
    method = (f"control.disk_margins (python-control {control.__version__}, mu upper bound via "
              f"slycot ab13md for MIMO) on {len(omega)} log-spaced w in [{omega[0]:.0e}, {omega[-1]:.0e}] "
              "rad/s, refined on 201 points around the minimum; skew 0")
    return DiskMargin(loop=loop, alpha=float(a), omega=float(w), gain_range=rng, gain_db=db,
                      phase_deg=pm, method=method)


@dataclass(frozen=True)
class DiskMargins:
    """Loop-at-a-time and all-loops-at-once balanced disk margins at the plant input.

    Attributes
    ----------
    per_loop : (m,) DiskMargin, loop i broken, the others closed
    all_loops : DiskMargin, simultaneous independent perturbations on all inputs (mu upper
        bound -> the reported alpha is a guaranteed, possibly conservative, lower bound)
    """

    per_loop: tuple
    all_loops: DiskMargin


def disk_margins(A, B, Ac, Bc, Cc, Dc, *, omega: np.ndarray | None = None,
                 per_decade: int = 200) -> DiskMargins:
    """Balanced disk margins at the plant input (python-control's ``disk_margins``).

    python-control uses negative feedback ``S = (I + L)^-1``; our loop closes with ``u = +L u``,
    so it is given ``-L``.

    Parameters
    ----------
    A, B, Ac, Bc, Cc, Dc : plant and controller, shapes as in :func:`delay_margin`
    omega : rad/s — frequency grid; default log grid 1e-3 .. max(1e5, 100 x fastest mode)
    per_decade : points per decade of the default grid

    Returns
    -------
    DiskMargins
    """
    import control

    A_ol, B_ol, C_ol = open_loop(A, B, Ac, Bc, Cc, Dc)
    m = B_ol.shape[1]
    if omega is None:
        omega = frequency_grid(A_ol, B_ol, C_ol, per_decade=per_decade)
    per_loop = []
    for i in range(m):
        others = np.eye(m)
        others[i, i] = 0.0
        Ai = A_ol + B_ol @ others @ C_ol  # the other loops closed (u_j = du_j)
        Li = control.ss(Ai, B_ol[:, [i]], -C_ol[[i], :], 0)
        per_loop.append(_disk(Li, omega, i))
    try:
        all_loops = _disk(control.ss(A_ol, B_ol, -C_ol, np.zeros((m, m))), omega, "all")
    except control.ControlMIMONotImplemented:  # slycot is a dependency; a partial install lacks it
        from .design import DesignError

        raise DesignError("the all-loops disk margin needs slycot (SLICOT's mu bound): pip install slycot") from None
    return DiskMargins(per_loop=tuple(per_loop), all_loops=all_loops)
