"""The linear loop of a design broken at the plant input, and the tools its margins are found with.

The loop
--------
Plant ``x' = A x + B u`` (x (16,), u (4,) deviations from hover), controller from the error
``e = x - x_ref`` (reference 0 here) to ``du``: ``c' = Ac c + Bc e``, ``du = Cc c + Dc e``,
and ``u = du``.  Broken at the plant input, the open loop from ``u`` to ``du`` is

    xi' = A_ol xi + B_ol u,   du = C_ol xi,   xi = [x; c],
    A_ol = [[A, 0], [Bc, Ac]],  B_ol = [B; 0],  C_ol = [Dc, Cc],

i.e. ``L(s) = [Cc (sI - Ac)^-1 Bc + Dc] (sI - A)^-1 B`` (4x4, strictly proper), closed with
*positive* feedback ``u = L u`` (the controller's minus signs are inside ``Cc, Dc``).
A plain LQR is the special case ``n_c = 0``, ``Dc = -K``.

Every margin is "the first loss of stability": the parameter (delay, lag, sample time,
mass) is scanned away from its nominal value on a grid and the first unstable grid point
is bisected against the last stable one (:func:`scan_bisect`).  Stability regions need
not be intervals (a delay loop can regain stability at larger delays); values beyond the
first loss are never reported.  Each result records its tolerance and method.

Units: seconds, rad/s, kg; gains are ratios (and dB), phases degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import scipy.linalg


@dataclass(frozen=True)
class Bracket:
    """Result of :func:`scan_bisect`.

    Attributes
    ----------
    stable : last parameter value found stable (nan if the first grid point is unstable)
    unstable : first parameter value found unstable (inf / -inf if none on the grid)
    evaluations : number of stability-predicate calls
    """

    stable: float
    unstable: float
    evaluations: int


def scan_bisect(stable: Callable[[float], bool], grid: Sequence[float], *, tol: float,
                integer: bool = False) -> Bracket:
    """Scan ``grid`` (monotone, nominal value first) for the first unstable point, then bisect.

    Parameters
    ----------
    stable : predicate, True if the loop is stable at that parameter value
    grid : (n,) monotone values (increasing or decreasing), ``grid[0]`` nominal
    tol : bisection stops at ``|unstable - stable| <= tol * |unstable|`` (relative)
    integer : bisect on integers instead, down to adjacent integers (``tol`` ignored)

    Returns
    -------
    Bracket — ``stable`` and ``unstable`` enclose the first loss of stability.
    """
    calls = 0

    def check(p):
        nonlocal calls
        calls += 1
        return stable(p)

    grid = list(grid)
    if not check(grid[0]):
        return Bracket(math.nan, float(grid[0]), calls)
    lo, hi = grid[0], None
    for p in grid[1:]:
        if not check(p):
            hi = p
            break
        lo = p
    if hi is None:
        return Bracket(float(lo), math.copysign(math.inf, grid[-1] - grid[0]), calls)
    while (abs(hi - lo) > 1) if integer else (abs(hi - lo) > tol * abs(hi)):
        mid = (lo + hi) // 2 if integer else 0.5 * (lo + hi)
        if check(mid):
            lo = mid
        else:
            hi = mid
    return Bracket(float(lo), float(hi), calls)


def open_loop(A, B, Ac, Bc, Cc, Dc) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The loop broken at the plant input (see the module docstring).

    Parameters
    ----------
    A : (n, n), B : (n, m) plant; Ac : (n_c, n_c), Bc : (n_c, n), Cc : (m, n_c), Dc : (m, n)

    Returns
    -------
    A_ol : (n + n_c, n + n_c), B_ol : (n + n_c, m), C_ol : (m, n + n_c)
        ``u = C_ol xi`` closes the loop (positive feedback); D_ol = 0.
    """
    A, B, Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, Ac, Bc, Cc, Dc))
    n, m = B.shape
    nc = Ac.shape[0] if Ac.size else 0
    Ac, Bc, Cc = Ac.reshape(nc, nc), Bc.reshape(nc, n), Cc.reshape(m, nc)
    A_ol = np.block([[A, np.zeros((n, nc))], [Bc, Ac]])
    B_ol = np.vstack([B, np.zeros((nc, m))])
    C_ol = np.hstack([Dc, Cc])
    return A_ol, B_ol, C_ol


def is_hurwitz(M: np.ndarray) -> bool:
    """True if every eigenvalue of ``M`` has a negative real part."""
    return M.shape[0] == 0 or bool(np.max(np.linalg.eigvals(M).real) < 0)


def is_schur(M: np.ndarray) -> bool:
    """True if the spectral radius of ``M`` is below one."""
    return M.shape[0] == 0 or bool(np.max(np.abs(np.linalg.eigvals(M))) < 1)


def zoh(A: np.ndarray, B: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH over ``t`` seconds: ``Phi = e^{A t}``, ``Gamma = int_0^t e^{A s} ds B``.

    The one discretization of the project: the simulator's sampled controller and observer
    (:mod:`poledrone.sim.loop`) and the sampled loop of the margins use it (for a state-space
    block, C and D are unchanged by ZOH, as in ``scipy.signal.cont2discrete(..., "zoh")``).
    """
    n, m = B.shape
    if n == 0:
        return np.asarray(A, float).copy(), np.asarray(B, float).copy()
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * t)
    return E[:n, :n], E[:n, n:]


def loop_frequency_response(A_ol, B_ol, C_ol, omega) -> np.ndarray:
    """``L(j w) = C_ol (j w I - A_ol)^-1 B_ol`` at every ``omega`` (rad/s); shape (len(omega), m, m)."""
    omega = np.atleast_1d(np.asarray(omega, float))
    n = A_ol.shape[0]
    out = np.empty((len(omega), C_ol.shape[0], B_ol.shape[1]), complex)
    for k in range(0, len(omega), 2000):  # batches keep the stacked solve small
        w = omega[k:k + 2000]
        M = 1j * w[:, None, None] * np.eye(n) - A_ol
        out[k:k + 2000] = C_ol @ np.linalg.solve(M, np.broadcast_to(B_ol, (len(w),) + B_ol.shape))
    return out


def frequency_grid(A_ol, B_ol, C_ol, *, w_min=1e-3, w_max=1e5, per_decade=2000) -> np.ndarray:
    """Log grid from ``w_min`` up to at least ``w_max`` and 100 x the fastest closed-loop mode."""
    fastest = np.max(np.abs(np.linalg.eigvals(A_ol + B_ol @ C_ol)))
    top = max(w_max, 100.0 * fastest)
    decades = math.log10(top / w_min)
    return np.logspace(math.log10(w_min), math.log10(top), int(decades * per_decade) + 1)



def lag_loop(A_ol, B_ol, C_ol, tau_m: float) -> np.ndarray:
    """Closed-loop matrix of the loop with a lag ``1 / (tau_m s + 1)`` (tau_m in s) on each input."""
    m = B_ol.shape[1]
    return np.block([[A_ol, B_ol], [C_ol / tau_m, -np.eye(m) / tau_m]])



def sampled_loop(A, B, Ac, Bc, Cc, Dc, *, Ts: float, delay: float = 0.0) -> np.ndarray:
    """Transition matrix of the sampled loop with sample time ``Ts`` and input delay ``delay``.

    Parameters
    ----------
    Ts : s; delay : s, ``delay = (n + f) Ts`` with n whole samples and 0 <= f < 1

    Returns
    -------
    M : (n_x + n_c + m n', same), n' = n + (f > 0) — state [x_k; c_k; v_{k-1}, ..., v_{k-n'}],
        ``v_k = Cd c_k + Dd x_k`` the controller output; over [k Ts, k Ts + f Ts) the plant sees
        ``v_{k-n-1}``, then ``v_{k-n}``.
    """
    A, B, Dc = np.asarray(A, float), np.asarray(B, float), np.asarray(Dc, float)
    nx, m = B.shape
    nc = np.asarray(Ac).shape[0] if np.asarray(Ac).size else 0
    if nc:
        (Acd, Bcd), Ccd, Dcd = zoh(np.asarray(Ac, float), np.asarray(Bc, float), Ts), np.asarray(Cc, float), Dc
    else:
        Acd, Bcd, Ccd, Dcd = np.zeros((0, 0)), np.zeros((0, nx)), np.zeros((m, 0)), Dc
    n_whole = int(math.floor(delay / Ts + 1e-12))
    f = max(delay / Ts - n_whole, 0.0)
    if f < 1e-12:
        f = 0.0
    Phi, _ = zoh(A, B, Ts)
    Phi2, Gam2 = zoh(A, B, (1 - f) * Ts)     # last part of the interval: v_{k-n}
    _, Gam1f = zoh(A, B, f * Ts)             # first part: v_{k-n-1}
    Gam1 = Phi2 @ Gam1f
    n_slots = n_whole + (1 if f > 0 else 0)  # past outputs the plant still needs
    nb = m * n_slots
    N = nx + nc + nb
    V = np.hstack([Dcd, Ccd, np.zeros((m, nb))])  # v_k as a row block of the state

    def slot(j):  # selector of v_{k-j}
        if j == 0:
            return V
        S = np.zeros((m, N))
        S[:, nx + nc + m * (j - 1): nx + nc + m * j] = np.eye(m)
        return S

    M = np.zeros((N, N))
    M[:nx] = Gam2 @ slot(n_whole) + (Gam1 @ slot(n_whole + 1) if f > 0 else 0.0)
    M[:nx, :nx] += Phi
    M[nx:nx + nc, :nx] = Bcd
    M[nx:nx + nc, nx:nx + nc] = Acd
    if n_slots:
        M[nx + nc:nx + nc + m] = V
        M[nx + nc + m:, nx + nc:N - m] = np.eye(nb - m)
    return M
