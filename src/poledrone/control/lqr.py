"""The cross-term LQR: its four assumptions checked, its gain, and the checked solution.

The FS-LQR (and the plain LQR, with N = 0) minimizes ``J = int x' Q x + 2 x' N u + u' R u dt``.
scipy's ``solve_continuous_are`` accepts an indefinite cost silently, so :func:`solve_lqr`
first checks the thesis's assumptions (R > 0, Q_bar = Q - N R^-1 N' >= 0, (A_bar, B)
stabilizable, (A_bar, Q_bar^1/2) detectable, A_bar = A - B R^-1 N') and raises
:class:`~.errors.DesignError` naming the first that fails, and the states to weight when the
cost does not see a mode.  The Riccati equation is solved from the ordered real Schur form of
its balanced Hamiltonian matrix (:func:`care`), about 40 % of the time of scipy's solver (the
same equation through a (2n + m) pencil and a QZ decomposition), which it falls back to where R
is poorly conditioned, the Schur route fails, or its solution's Riccati residual exceeds
RES_RTOL of the equation's terms (the Hamiltonian, formed with R^-1, loses accuracy where the
cross term cancels most of Q or the states are badly scaled).  On the shipped configs' designs the
gains agree to 1e-14 to 8e-12 of their size (the thesis design 7e-14, the badly scaled Crazyflie
8e-12; the tests hold every gain to ``control.lqr`` and to scipy's).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import LinAlgError, lu_factor, lu_solve, matrix_balance, schur, solve_continuous_are
from scipy.linalg.lapack import dtrsen

from ..model.analysis import unreachable_unstable_modes
from ..model.names import INPUT_NAMES
from .errors import DesignError, quiet_numerics

R_RTOL = 1e-12  # R_a counts as singular below this eigenvalue ratio
R_COND_SCHUR = 1e6  # the Hamiltonian is formed with R^-1 up to this condition number of R; beyond, scipy's pencil
QBAR_ROUNDING = 64  # Q_bar's eigenvalues count as negative below -(1e-9 |Q_bar| + this x n eps x |terms|)
RES_RTOL = 1e-11  # the Schur route's Riccati residual, relative to the equation's terms, above which scipy's is tried
CL_MARGIN = 1e-9  # the closed loop's slowest mode must lie this share of its fastest one (at least 1) left of the axis


def check_lqr_assumptions(A, B, Q, R, N, *, names: tuple[str, ...]) -> None:
    """Raise DesignError naming the first failed assumption of the cross-term LQR."""
    r_eigs = np.linalg.eigvalsh(R)
    if r_eigs.min() <= R_RTOL * max(1.0, r_eigs.max()):
        raise DesignError(_r_a_problem(R, r_eigs))
    R_inv = np.linalg.inv(R)
    NRN = N @ R_inv @ N.T
    Q_bar = Q - NRN
    Q_bar = 0.5 * (Q_bar + Q_bar.T)
    q_eigs, q_vecs = np.linalg.eigh(Q_bar)
    # Q_bar is a difference: where the cross term cancels most of Q (an input filter's block, exactly
    # zero for a square D_r), its rounding is of the size of the terms, not of Q_bar
    rounding = QBAR_ROUNDING * Q.shape[0] * np.finfo(float).eps * max(np.abs(Q).max(initial=0.0),
                                                                    np.abs(NRN).max(initial=0.0))
    if q_eigs.min() < -(1e-9 * max(1.0, np.abs(q_eigs).max()) + rounding):
        raise DesignError(f"Q_bar = Q_a - N_a R_a^-1 N_a^T is indefinite (min eigenvalue {q_eigs.min():.3g})")
    A_bar = A - B @ R_inv @ N.T
    bad = unreachable_unstable_modes(A_bar, B)
    if bad:
        raise DesignError(f"(A_bar, B_a) is not stabilizable: uncontrollable mode(s) {_fmt_modes(bad)}")
    H = (q_vecs * np.sqrt(np.clip(q_eigs, 0.0, None))) @ q_vecs.T
    bad = unreachable_unstable_modes(A_bar.T, H.T)
    if bad:
        raise DesignError(
            f"(A_bar, Q_bar^1/2) is not detectable: mode(s) {_fmt_modes(bad)} carry no cost "
            f"(give a nonzero weight to {_weightless(bad, A_bar, H, names)})"
        )


def _r_a_problem(R: np.ndarray, r_eigs: np.ndarray) -> str:
    """Why R_a is not positive definite: inputs without weight, or weights negligible next to another's."""
    diag = np.diag(R)
    scale = max(1.0, float(r_eigs.max()))
    zero = [INPUT_NAMES[i] for i in range(R.shape[0]) if diag[i] <= 0.0]
    if zero or r_eigs.max() <= 0.0:
        return (f"R_a is not positive definite (min eigenvalue {r_eigs.min():.3g}): the weight on "
                f"{', '.join(zero) or 'an input'} has no high-frequency gain")
    small = [INPUT_NAMES[i] for i in range(R.shape[0]) if diag[i] <= R_RTOL * scale]
    big = [INPUT_NAMES[i] for i in range(R.shape[0]) if diag[i] > R_RTOL * scale]
    if small and big:
        ratio = float(diag[[INPUT_NAMES.index(n) for n in small]].min() / diag.max())
        return (f"R_a is numerically singular (its diagonal spans a ratio of {ratio:.3g}, below {R_RTOL:g}): "
                f"the high-frequency weight on {', '.join(big)} dwarfs that on {', '.join(small)}; "
                "bring the input weights within 1e6 of each other")
    return (f"R_a is not positive definite (eigenvalues {r_eigs.min():.3g} to {r_eigs.max():.3g}, "
            f"ratio below {R_RTOL:g}): the input weights' high-frequency gains are too small")


def _distinct(modes: list[complex]) -> list[complex]:
    out: list[complex] = []
    for m in modes:
        if all(abs(m - o) > 1e-6 * max(1.0, abs(m)) for o in out):
            out.append(m)
    return out


def _fmt_modes(modes: list[complex]) -> str:
    return ", ".join(f"{m.real:.4g}{m.imag:+.4g}j" if abs(m.imag) > 1e-12 else f"{m.real:.4g}" for m in _distinct(modes))


def _weightless(modes, A_bar, H, names) -> str:
    """Name the states that span the undetectable mode(s): the PBH null space at each mode."""
    n = A_bar.shape[0]
    found = []
    for lam in _distinct(modes):
        M = np.vstack([lam * np.eye(n) - A_bar, H])
        _, sv, vh = np.linalg.svd(M)
        null = vh[sv <= 1e-9 * max(1.0, sv[0])] if sv.size == n else vh[-1:]
        for v in null:
            found.extend(names[i] for i in np.nonzero(np.abs(v) > 0.3)[0])
        if not null.size:
            found.extend(names[i] for i in np.argsort(-np.abs(vh[-1]))[:1])
    ordered = sorted(set(found), key=names.index)
    return ", ".join(ordered) or "the states of that mode"


def care(A, B, Q, R, N) -> np.ndarray:
    """The stabilizing solution S of A'S + SA - (SB + N) R^-1 (B'S + N') + Q = 0.

    The stable invariant subspace of the Hamiltonian ``[[A_bar, -B R^-1 B'], [-Q_bar, -A_bar']]``
    (A_bar = A - B R^-1 N', Q_bar = Q - N R^-1 N'), from its real Schur form ordered with the
    left-half-plane eigenvalues first, after the symmetric scaling diag(D, D^-1) scipy's solver
    uses (it keeps the Hamiltonian structure); S = U21 U11^-1, symmetrized.  Where R's condition
    number exceeds R_COND_SCHUR, or the route fails (not n stable eigenvalues, U11 singular, an
    asymmetric U11'U21: eigenvalues near the imaginary axis), scipy's ``solve_continuous_are``
    (s=N) solves it, and raises its own error when there is no stabilizing solution.  Where the
    Schur solution's residual (:func:`riccati_residual`) exceeds RES_RTOL, scipy's solver solves
    it too (its error, if any, propagates) and the solution with the smaller residual is returned
    (the check costs about 3 % of the Schur route; the thesis's design's residual is 7e-15).

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    Q : (n, n) symmetric array
    R : (m, m) symmetric positive definite array
    N : (n, m) array, the cross term (zeros for the plain LQR)

    Returns
    -------
    S : (n, n) symmetric array
    """
    A, B, Q, R, N = (np.array(M, dtype=float, ndmin=2) for M in (A, B, Q, R, N))
    if np.linalg.cond(R) <= R_COND_SCHUR:
        try:
            S = _care_schur(A, B, Q, R, N)
        except LinAlgError:
            pass
        else:
            res = riccati_residual(A, B, Q, R, N, S)
            if res <= RES_RTOL:
                return S
            S_sp = solve_continuous_are(A, B, Q, R, s=N)
            return S if res < riccati_residual(A, B, Q, R, N, S_sp) else S_sp
    return solve_continuous_are(A, B, Q, R, s=N)


def riccati_residual(A, B, Q, R, N, S) -> float:
    """The relative residual of S in the cross-term Riccati equation.

    Parameters
    ----------
    A : (n, n); B : (n, m); Q : (n, n); R : (m, m); N : (n, m) — the LQR problem (:func:`care`)
    S : (n, n) symmetric candidate solution

    Returns
    -------
    res : max |A'S + SA - (SB + N) R^-1 (B'S + N') + Q| over the largest element of its terms
        A'S, (SB + N) R^-1 (B'S + N') and Q (SA = (A'S)' for a symmetric S): 4e-16 to 1.5e-12 for
        the shipped configs' designs; NaN for a non-finite S (it compares as failing)
    """
    AtS = A.T @ S
    quad = (S @ B + N) @ np.linalg.solve(R, B.T @ S + N.T)
    scale = max(np.abs(AtS).max(), np.abs(quad).max(), np.abs(Q).max())
    res = np.abs(AtS + AtS.T - quad + Q).max()
    return float(res / scale) if scale > 0.0 else float(res)


def _care_schur(A, B, Q, R, N) -> np.ndarray:
    """:func:`care` through the Hamiltonian's ordered Schur form; LinAlgError where it fails."""
    n = A.shape[0]
    R_inv_Bt = np.linalg.solve(R, B.T)
    R_inv_Nt = np.linalg.solve(R, N.T)
    A_bar = A - B @ R_inv_Nt
    G = B @ R_inv_Bt
    Q_bar = Q - N @ R_inv_Nt
    H = np.block([[A_bar, -0.5 * (G + G.T)], [-0.5 * (Q_bar + Q_bar.T), -A_bar.T]])
    M = np.abs(H)
    np.fill_diagonal(M, 0.0)
    _, (sca, _) = matrix_balance(M, separate=True, permute=False)
    e = np.round((np.log2(sca[n:]) - np.log2(sca[:n])) / 2)  # diag(D, D^-1), D a power of two
    sca = 2.0 ** np.r_[e, -e]
    H *= sca[:, None] / sca[None, :]
    # schur(sort="lhp") would order through a Python callback from LAPACK's gees, where a
    # KeyboardInterrupt (a sweep's SIGTERM) makes f2py print to stderr; the same reordering
    # (gees calls trsen with these eigenvalues: a 2x2 block's diagonal is its pair's real part)
    # is done here with trsen directly
    T, U = schur(H, output="real", overwrite_a=True, check_finite=False)
    T, U, _, _, sdim, _, _, info = dtrsen((np.diag(T) < 0.0).astype(np.int32), T, U, job="N",
                                          overwrite_t=True, overwrite_q=True)
    if info != 0:
        raise LinAlgError("the Hamiltonian's eigenvalues could not be separated for reordering")
    if sdim != n or not np.all(np.diag(T)[:n] < 0.0):
        raise LinAlgError(f"{np.count_nonzero(np.diag(T) < 0.0)} stable eigenvalues of the Hamiltonian, not {n}")
    u00, u10 = U[:n, :n], U[n:, :n]
    if 1.0 / np.linalg.cond(u00) < np.spacing(1.0):
        raise LinAlgError("U11 is singular")
    u_sym = u00.T @ u10
    if np.linalg.norm(u_sym - u_sym.T, 1) > max(np.spacing(1000.0), 0.1 * np.linalg.norm(u_sym, 1)):
        raise LinAlgError("the Hamiltonian has eigenvalues too close to the imaginary axis")
    S = lu_solve(lu_factor(u00.T), u10.T).T * (sca[:n, None] * sca[:n])
    return 0.5 * (S + S.T)


def lqr_gain(A, B, Q, R, N) -> np.ndarray:
    """The cross-term LQR gain K = R^-1 (B'S + N'), S from :func:`care`.  No checks: see
    :func:`solve_lqr`.

    Returns
    -------
    K : (m, n)
    """
    A, B, Q, R, N = (np.array(M, dtype=float, ndmin=2) for M in (A, B, Q, R, N))
    S = care(A, B, Q, R, N)
    return np.linalg.solve(R, B.T @ S + N.T)


def solve_lqr(A, B, Q, R, N, *, names: tuple[str, ...]) -> np.ndarray:
    """Check the assumptions, solve the cross-term LQR, and verify the closed loop.

    Returns
    -------
    K : (m, n) gain for u = -K x
    """
    with quiet_numerics("checking the LQR assumptions"):
        check_lqr_assumptions(A, B, Q, R, N, names=names)
    try:
        with quiet_numerics("the Riccati equation"):
            K = lqr_gain(A, B, Q, R, N)
    except DesignError:
        raise
    except Exception as exc:  # scipy raises several types
        raise DesignError(f"the Riccati equation has no stabilizing solution ({' '.join(str(exc).split())})") from None
    K = np.asarray(K)
    if not np.all(np.isfinite(K)):
        raise DesignError("the Riccati equation has no finite solution (the gain is not finite)")
    poles = np.linalg.eigvals(A - B @ K)
    margin = CL_MARGIN * max(1.0, float(np.abs(poles).max()))
    slowest = poles[np.argmax(poles.real)]
    if not slowest.real < -margin:
        where = (f"lies within {margin:.2g} ({CL_MARGIN:g} of the fastest mode) of the imaginary axis: "
                 "a mode the weights barely move (a filter mode at a small weight: raise it) or one the cost does not see"
                 if slowest.real < 0.0 else "is not in the left half-plane")
        raise DesignError(f"the LQR closed loop is not stable to working accuracy: its slowest mode "
                          f"{slowest.real:.3g}{f' ± {abs(slowest.imag):.4g}j' if abs(slowest.imag) > 1e-12 else ''} {where}")
    return K
