"""Margins on the loop's timing: a common input delay, a motor lag and a ZOH sample time.

Each is the first loss of stability of the loop of :mod:`poledrone.control.loop` (the design's
linearized plant and its controller, broken at the plant input) as one parameter grows from its
nominal value: the delay exactly in the frequency domain, cross-checked on the sampled loop; the
lag and the sample time by scan and bisection on the spectrum of the augmented or sampled loop.
:mod:`poledrone.control.margins` gathers them with the disk margins and the mass range.  Units: s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .loop import (frequency_grid, is_hurwitz, is_schur, lag_loop, loop_frequency_response, open_loop,
                   sampled_loop, scan_bisect, zoh)


# --------------------------------------------------------------------------- delay
@dataclass(frozen=True)
class DelayMargin:
    """Largest common pure input delay keeping the continuous loop stable (first loss).

    Attributes
    ----------
    tau : s — exact (frequency-domain) delay margin; inf if no unit-modulus crossing
    omega : rad/s — frequency of the destabilising crossing
    tol : s — achieved bound on the error of ``tau`` (from the refined crossing bracket)
    crossings : ((omega rad/s, tau s), ...) — every unit-modulus crossing of an eigenvalue of
        L(jw) found, with its smallest delay, sorted by tau
    tau_discrete : (stable s, unstable s) — second method: k h and (k + 1) h, k the largest
        stable whole-step delay of the sampled loop with step ``step``
    step : s — h of the second method
    agreement : s — |tau - midpoint of tau_discrete|; expected O(h) (a hold adds ~h/2)
    method, note : text
    """

    tau: float
    omega: float
    tol: float
    crossings: tuple
    tau_discrete: tuple
    step: float
    agreement: float
    method: str = ("exact: smallest tau = mod(arg lambda_i(jw_c), 2 pi) / w_c over the w_c where an "
                   "eigenvalue of L(jw) has modulus 1; crossings bracketed on a dense log grid by the "
                   "count of eigenvalues with |lambda| > 1 (no eigenvalue tracking) and bisected. "
                   "check: ZOH-sampled loop with step h, delay of k steps as buffer states, "
                   "spectral radius < 1, scan + bisection on k")
    note: str = ("first loss of stability only: delay-stability regions need not be intervals; "
                 "crossings below the grid's lowest frequency or two crossings between adjacent "
                 "grid points would be missed (the discrete check would then disagree)")


def _unit_crossings(A_ol, B_ol, C_ol, omega, *, rtol):
    """(w_c, tau_c, tau error) of every unit-modulus eigenvalue crossing of L(jw) on the grid."""
    def count(w):
        return int(np.sum(np.abs(np.linalg.eigvals(loop_frequency_response(A_ol, B_ol, C_ol, w)[0])) > 1))

    def tau_at(w):
        lam = np.linalg.eigvals(loop_frequency_response(A_ol, B_ol, C_ol, w)[0])
        i = np.argmin(np.abs(np.log(np.abs(lam))))
        return np.mod(np.angle(lam[i]), 2 * np.pi) / w

    lam = np.linalg.eigvals(loop_frequency_response(A_ol, B_ol, C_ol, omega))
    counts = np.sum(np.abs(lam) > 1, axis=1)
    out = []
    for k in np.flatnonzero(np.diff(counts)):
        lo, hi = omega[k], omega[k + 1]
        c_lo = counts[k]
        while True:
            t_lo, t_hi = tau_at(lo), tau_at(hi)
            if abs(t_hi - t_lo) <= rtol * max(t_lo, t_hi) or hi - lo <= 1e-14 * hi:
                break
            mid = 0.5 * (lo + hi)
            if count(mid) == c_lo:
                lo = mid
            else:
                hi = mid
        # an angle near 0 / 2 pi can wrap between the bracket ends: take the smaller one
        out.append((0.5 * (lo + hi), min(t_lo, t_hi), abs(t_hi - t_lo)))
    return out


def discrete_delay_stable(A_ol, B_ol, C_ol, *, step: float, k: int) -> bool:
    """Stability of the loop sampled with step ``h`` and a delay of ``k`` whole steps.

    ``xi_{j+1} = Phi xi_j + Gamma u_j``, ``u_j = C_ol xi_{j-k}`` (held over a step), with
    ``(Phi, Gamma)`` the exact ZOH of the open loop; the k delayed outputs are buffer states.
    """
    Phi, Gam = zoh(A_ol, B_ol, step)
    n, m = B_ol.shape
    k = int(k)
    if k == 0:
        return is_schur(Phi + Gam @ C_ol)
    N = n + m * k
    M = np.zeros((N, N))
    M[:n, :n] = Phi
    M[:n, N - m:] = Gam                     # u_j = oldest buffered output
    M[n:n + m, :n] = C_ol                   # newest slot <- C_ol xi_j
    M[n + m:, n:N - m] = np.eye(m * (k - 1))  # shift
    return is_schur(M)


def delay_margin(A, B, Ac, Bc, Cc, Dc, *, tol: float = 1e-6, step: float | None = None,
                 steps_per_margin: int = 50, w_min: float = 1e-3, w_max: float = 1e5,
                 per_decade: int = 2000, check: bool = True) -> DelayMargin:
    """Largest common pure delay on all plant inputs keeping the loop stable.

    Parameters
    ----------
    A : (n, n), B : (n, m) — plant; Ac : (n_c, n_c), Bc : (n_c, n), Cc : (m, n_c), Dc : (m, n) — controller
    tol : relative tolerance on tau for the crossing refinement (dimensionless)
    step : s — h of the discrete cross-check; default ``tau / steps_per_margin``
    steps_per_margin : default resolution of the cross-check (its error is ~1/steps_per_margin)
    w_min, w_max : rad/s — frequency grid bounds (w_max raised to 100 x the fastest closed-loop mode)
    per_decade : grid points per decade
    check : run the sampled cross-check (``tau_discrete``, ``agreement`` nan without it)

    Returns
    -------
    DelayMargin (tau = 0 if the undelayed loop is unstable)
    """
    A_ol, B_ol, C_ol = open_loop(A, B, Ac, Bc, Cc, Dc)
    if not is_hurwitz(A_ol + B_ol @ C_ol):
        return DelayMargin(0.0, math.nan, 0.0, (), (math.nan, 0.0), math.nan, math.nan,
                           note="undelayed loop unstable")
    omega = frequency_grid(A_ol, B_ol, C_ol, w_min=w_min, w_max=w_max, per_decade=per_decade)
    found = sorted(_unit_crossings(A_ol, B_ol, C_ol, omega, rtol=tol), key=lambda c: c[1])
    if found:
        w_c, tau, err = found[0]
    else:
        w_c, tau, err = math.nan, math.inf, 0.0
    if not check:
        return DelayMargin(tau=tau, omega=w_c, tol=max(err, tol * tau) if math.isfinite(tau) else 0.0,
                           crossings=tuple((w, t) for w, t, _ in found), tau_discrete=(math.nan, math.nan),
                           step=math.nan, agreement=math.nan)
    h = step if step is not None else (tau / steps_per_margin if math.isfinite(tau) else 1e-3)
    k_grid = [0] + [2 ** i for i in range(0, int(math.log2(4 * steps_per_margin)) + 2)]
    br = scan_bisect(lambda k: discrete_delay_stable(A_ol, B_ol, C_ol, step=h, k=int(k)), k_grid,
                     tol=0, integer=True)
    tau_d = (br.stable * h, br.unstable * h)
    agreement = abs(tau - 0.5 * (tau_d[0] + tau_d[1])) if math.isfinite(tau_d[1]) else math.inf
    return DelayMargin(tau=tau, omega=w_c, tol=max(err, tol * tau) if math.isfinite(tau) else 0.0,
                       crossings=tuple((w, t) for w, t, _ in found), tau_discrete=tau_d, step=h,
                       agreement=agreement)


# --------------------------------------------------------------------------- motor lag
@dataclass(frozen=True)
class LagMargin:
    """Largest first-order actuator lag time constant on all inputs (first loss).

    Attributes
    ----------
    tau_m : s — last stable value (bracket lower end); inf if stable on the whole grid
    bracket : (stable s, unstable s)
    tol : relative bisection tolerance
    method, note : text
    """

    tau_m: float
    bracket: tuple
    tol: float
    method: str = ("augmented loop u_act' = (u_cmd - u_act) / tau_m on every input, stable iff "
                   "max Re eig < 0; log-grid scan of tau_m then bisection")
    note: str = "first loss of stability on the grid"


def motor_lag_margin(A, B, Ac, Bc, Cc, Dc, *, tol: float = 1e-6,
                     grid: Sequence[float] | None = None) -> LagMargin:
    """Largest motor time constant tau_m (s) keeping the loop stable.

    Parameters
    ----------
    A, B, Ac, Bc, Cc, Dc : plant and controller, shapes as in :func:`delay_margin`
    tol : relative tolerance on tau_m
    grid : s — increasing scan grid, default ``[0, logspace(-7, 1, 81)]`` (tau_m = 0 is nominal)

    Returns
    -------
    LagMargin
    """
    A_ol, B_ol, C_ol = open_loop(A, B, Ac, Bc, Cc, Dc)
    grid = list(grid) if grid is not None else [0.0] + list(np.logspace(-7, 1, 81))

    def stable(t):
        return is_hurwitz(A_ol + B_ol @ C_ol) if t == 0 else is_hurwitz(lag_loop(A_ol, B_ol, C_ol, t))

    br = scan_bisect(stable, grid, tol=tol)
    tau_m = br.stable if math.isfinite(br.unstable) else math.inf  # stable on the whole grid: no margin found
    return LagMargin(tau_m=tau_m, bracket=(br.stable, br.unstable), tol=tol)


# --------------------------------------------------------------------------- sample time
@dataclass(frozen=True)
class SampleTimeMargin:
    """Largest ZOH sample time Ts keeping the sampled loop stable (first loss).

    Attributes
    ----------
    Ts : s — last stable value; inf if stable on the whole grid
    bracket : (stable s, unstable s)
    delay_samples : extra delay as a multiple of Ts (may be fractional)
    delay : s — extra fixed delay
    tol : relative bisection tolerance
    method, note : text
    """

    Ts: float
    bracket: tuple
    delay_samples: float
    delay: float
    tol: float
    method: str = ("controller discretized exactly (ZOH, as the simulator's sampled controller), plant exact "
                   "ZOH; du_k = Cd c_k + Dd e_k applied over [k Ts, (k+1) Ts) after the extra delay "
                   "(whole samples as buffer states, the fractional part by splitting the held "
                   "interval = modified z-transform); stable iff spectral radius < 1; log-grid scan "
                   "then bisection")
    note: str = "first loss of stability on the grid"


def max_sample_time(A, B, Ac, Bc, Cc, Dc, *, tol: float = 1e-6, delay_samples: float = 0.0,
                    delay: float = 0.0, grid: Sequence[float] | None = None) -> SampleTimeMargin:
    """Largest ZOH sample time Ts (s) keeping the sampled loop stable.

    Parameters
    ----------
    A, B, Ac, Bc, Cc, Dc : plant and controller, shapes as in :func:`delay_margin`
    tol : relative tolerance on Ts
    delay_samples : extra input delay as a multiple of Ts (1.0 = one-sample computation delay)
    delay : s — extra fixed input delay
    grid : s — increasing scan grid of Ts, default ``logspace(-7, 0, 71)``

    Returns
    -------
    SampleTimeMargin (the first grid point is taken as nominal; Ts = nan if it is unstable)
    """
    grid = list(grid) if grid is not None else list(np.logspace(-7, 0, 71))

    def stable(Ts):
        return is_schur(sampled_loop(A, B, Ac, Bc, Cc, Dc, Ts=Ts, delay=delay + delay_samples * Ts))

    br = scan_bisect(stable, grid, tol=tol)
    return SampleTimeMargin(Ts=br.stable if math.isfinite(br.unstable) else math.inf, bracket=(br.stable, br.unstable),
                            delay_samples=delay_samples, delay=delay, tol=tol)


def lagged_plant(A, B, Ac, Bc, Cc, Dc, *, tau_m: float) -> tuple[np.ndarray, ...]:
    """The loop with a first-order lag ``1 / (tau_m s + 1)`` (s) on each plant input folded into the plant.

    Returns
    -------
    A, B, Ac, Bc, Cc, Dc of the same loop with the plant state ``[x; u_act]``; the controller still
    sees ``x`` only (zero columns on ``u_act``).
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    n, m = B.shape
    A_l = np.block([[A, B], [np.zeros((m, n)), -np.eye(m) / tau_m]])
    B_l = np.vstack([np.zeros((n, m)), np.eye(m) / tau_m])
    Bc = np.asarray(Bc, float).reshape(-1, n)
    return A_l, B_l, Ac, np.hstack([Bc, np.zeros((Bc.shape[0], m))]), Cc, np.hstack([np.asarray(Dc, float),
                                                                                   np.zeros((m, m))])

