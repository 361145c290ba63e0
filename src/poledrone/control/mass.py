"""The range of flown masses a fixed controller keeps stable, around the mass it was designed for.

The flown plant is linearized at its own hover for each mass; the controller is unchanged.  The
first loss of stability below and above the design mass is found by a geometric scan and
bisection (:func:`~poledrone.control.loop.scan_bisect`).  Units: kg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .loop import is_hurwitz, open_loop, scan_bisect


@dataclass(frozen=True)
class MassRange:
    """Flown-plant masses (design and controller fixed) keeping the loop stable.

    Attributes
    ----------
    design_mass : kg
    m_lo, m_hi : kg — last stable masses below / above the design mass; if no loss was found
        on the scan (``lo_found`` / ``hi_found`` False) they are the scan's ends, not limits
    bracket_lo, bracket_hi : (stable kg, unstable kg); unstable -inf / inf if none found
    lo_found, hi_found : whether a loss of stability was found below / above
    tol : relative bisection tolerance
    method : text
    """

    design_mass: float
    m_lo: float
    m_hi: float
    bracket_lo: tuple
    bracket_hi: tuple
    lo_found: bool
    hi_found: bool
    tol: float
    method: str = ("flown plant linearized at its own hover (thrust m g; the z integrator absorbs the "
                   "feed-forward mismatch), controller unchanged; stable iff max Re eig < 0; "
                   "geometric scan from the design mass down and up, then bisection")


def mass_range(plant_at: Callable[[float], tuple[np.ndarray, np.ndarray]], Ac, Bc, Cc, Dc, *,
               design_mass: float, tol: float = 1e-6, max_factor: float = 1e3,
               points: int = 61) -> MassRange:
    """Interval of flown masses around the design mass where the loop stays stable.

    Parameters
    ----------
    plant_at : mass kg -> (A (n, n), B (n, m)) of the flown plant at its own hover; see
        :func:`~poledrone.control.margins.margins_of_design`
    Ac, Bc, Cc, Dc : the controller (unchanged), shapes as in :func:`~poledrone.control.time_margins.delay_margin`
    design_mass : kg
    tol : relative tolerance on the masses
    max_factor : scan down to design_mass / max_factor and up to design_mass * max_factor
    points : grid points each way

    Returns
    -------
    MassRange
    """
    def stable(mass):
        A_ol, B_ol, C_ol = open_loop(*plant_at(mass), Ac, Bc, Cc, Dc)
        return is_hurwitz(A_ol + B_ol @ C_ol)

    down = scan_bisect(stable, design_mass * np.geomspace(1, 1 / max_factor, points), tol=tol)
    up = scan_bisect(stable, design_mass * np.geomspace(1, max_factor, points), tol=tol)
    return MassRange(design_mass=design_mass, m_lo=down.stable, m_hi=up.stable,
                     bracket_lo=(down.stable, down.unstable), bracket_hi=(up.stable, up.unstable),
                     lo_found=math.isfinite(down.unstable) and math.isfinite(down.stable),
                     hi_found=math.isfinite(up.unstable) and math.isfinite(up.stable), tol=tol)

