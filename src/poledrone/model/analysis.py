"""Numerically robust controllability / observability tests (docs/model.md, "Numerics").

``rank(ctrb(A, B))`` fails on the FS-LQR's augmented pair: the input-filter pole at
667 rad/s raised to the 24th power swamps double precision (numpy says 4 of 25, the
thesis's MATLAB said 3).  Here the rank is the dimension of the controllable subspace
from an orthogonal staircase reduction (Van Dooren; what SLICOT ``ab01nd`` does), and
the margin is the PBH distance: the smallest ``sigma_min([lambda I - A, B])`` over the
eigenvalues of A, relative to ``||[A, B]||``.  Both work on the balanced pair
(:func:`balance`), so the verdicts do not depend on the units of the states.  A margin near 1e-16 means a mode that is
uncontrollable to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import matrix_balance

REL_TOL = 1e-9  # a singular value below REL_TOL * ||[A, B]|| counts as zero


@dataclass(frozen=True)
class RankReport:
    """Result of a controllability (or, by duality, observability) test.

    Attributes
    ----------
    rank : dimension of the controllable (observable) subspace
    n : state dimension
    margin : min over eigenvalues of sigma_min([lambda I - A, B]) / ||[A, B]||
    weakest_mode : the eigenvalue where that minimum is reached
    """

    rank: int
    n: int
    margin: float
    weakest_mode: complex

    @property
    def full(self) -> bool:
        return self.rank == self.n

    def as_dict(self) -> dict:
        return {"rank": self.rank, "n": self.n, "margin": self.margin,
                "weakest_mode": [self.weakest_mode.real, self.weakest_mode.imag]}


def balance(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal state and input scaling of (A, B), as SLICOT TB01ID balances [A B; 0 0].

    A similarity ``D_x^-1 A D_x`` and an input scaling ``D_x^-1 B D_u`` change neither
    controllability nor the eigenvalues, but make the rank decisions independent of units
    (a state in mm next to one in km).
    """
    n, m = B.shape
    S = np.zeros((n + m, n + m))
    S[:n, :n], S[:n, n:] = A, B
    _, (d, _) = matrix_balance(S, permute=False, separate=True)
    dx, du = d[:n], d[n:]
    return A * dx[None, :] / dx[:, None], B * du[None, :] / dx[:, None]


def staircase(A: np.ndarray, B: np.ndarray, *, rel_tol: float = REL_TOL) -> tuple[int, np.ndarray]:
    """Orthogonal staircase reduction of (A, B).

    Returns
    -------
    rank : dimension of the controllable subspace
    A_unc : (n - rank, n - rank) the uncontrollable block (its eigenvalues are the
        uncontrollable modes, computed without any eigenvalue of A being needed)
    """
    A, B = balance(np.asarray(A, float), np.asarray(B, float))
    tiny = np.finfo(float).tiny
    # the first step ranks B against its own norm (a small weight is still a weight), later
    # steps rank blocks of the transformed A against the norm of A
    scale = max(np.linalg.norm(B, 2), tiny)
    a_scale = max(np.linalg.norm(A, 2), np.linalg.norm(B, 2), tiny)
    a, b = np.array(A, float), np.array(B, float)
    reached = 0
    while a.shape[0] > 0 and b.size:
        u, s, _ = np.linalg.svd(b, full_matrices=True)
        r = int(np.sum(s > rel_tol * scale))
        scale = a_scale
        if r == 0:
            break
        reached += r
        t = u.T @ a @ u
        b, a = t[r:, :r], t[r:, r:]
    return reached, a


def staircase_rank(A: np.ndarray, B: np.ndarray, *, rel_tol: float = REL_TOL) -> int:
    """Dimension of the controllable subspace of (A, B) by orthogonal staircase reduction."""
    return staircase(A, B, rel_tol=rel_tol)[0]


def pbh_margins(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues of A and the relative sigma_min of [lambda I - A, B] at each (balanced pair)."""
    A, B = balance(np.asarray(A, float), np.asarray(B, float))
    n = A.shape[0]
    scale = max(np.linalg.norm(np.hstack([A, B]), 2), np.finfo(float).tiny)
    lams = np.linalg.eigvals(A)
    # every [lambda I - A, B] stacked: one call of LAPACK's SVD loop instead of one per eigenvalue
    pencils = np.concatenate([lams[:, None, None] * np.eye(n) - A, np.broadcast_to(B, (lams.size, *B.shape))], axis=2)
    margins = np.linalg.svd(pencils, compute_uv=False)[:, -1] / scale
    return lams, margins


def controllability(A: np.ndarray, B: np.ndarray) -> RankReport:
    """Controllability of (A, B): staircase rank and PBH margin."""
    lams, margins = pbh_margins(A, B)
    k = int(np.argmin(margins))
    return RankReport(rank=staircase_rank(A, B), n=A.shape[0], margin=float(margins[k]),
                      weakest_mode=complex(lams[k]))


def observability(A: np.ndarray, C: np.ndarray) -> RankReport:
    """Observability of (A, C), by duality with (A^T, C^T)."""
    return controllability(A.T, C.T)


def unreachable_unstable_modes(A: np.ndarray, B: np.ndarray, *, rel_tol: float = REL_TOL) -> list[complex]:
    """Uncontrollable modes with Re >= 0: empty iff (A, B) is stabilizable.

    The modes are the eigenvalues of the staircase's uncontrollable block, so a repeated
    eigenvalue that ``eigvals(A)`` computes inexactly cannot hide one.
    """
    _, a_unc = staircase(A, B, rel_tol=rel_tol)
    if a_unc.shape[0] == 0:
        return []
    lams = np.linalg.eigvals(a_unc)
    tol = 1e-9 * max(1.0, float(np.linalg.norm(A, 2)))
    return [complex(lam) for lam in lams if lam.real >= -tol]
