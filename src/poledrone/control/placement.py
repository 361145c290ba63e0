"""Robust pole placement (Tits-Yang "YT"), the algorithm behind ``control.place``.

``control.place(A, B, p)`` calls ``scipy.signal.place_poles(A, B, p, method="YT")``, and
importing ``scipy.signal`` costs more than a whole ``poledrone run``.  This module is a
line-by-line port of that YT path (scipy 1.17, ``scipy/signal/_ltisys.py``; BSD-3-Clause,
Copyright (c) 2001-2002 Enthought, Inc. and 2003-2024 SciPy Developers) on ``numpy`` and
``scipy.linalg.qr`` only.  It performs the same floating-point operations in the same
order, so the gain equals ``control.place``'s; the tests check it against both.

With more inputs than one the placing gain is not unique: YT picks the one whose
closed-loop eigenvectors are as well conditioned as it can (it maximizes
``|det X|`` of the normalized eigenvector matrix), iterating until ``|det X|`` changes by
less than ``rtol`` (at most ``maxiter`` sweeps).

References: A. L. Tits, Y. Yang, "Globally convergent algorithms for robust pole
assignment by state feedback", IEEE TAC 41 (1996); J. Kautsky, N. K. Nichols,
P. Van Dooren, "Robust pole assignment in linear state feedback", IJC 41 (1985).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.linalg import qr as s_qr


def place(A, B, poles, *, rtol: float = 1e-3, maxiter: int = 30) -> np.ndarray:
    """Gain K with eig(A - B K) = ``poles`` (YT), like ``control.place(A, B, poles)``.

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array
    poles : (n,) complex, conjugate pairs complete; none repeated more than rank(B) times

    Returns
    -------
    K : (m, n) real array

    Raises
    ------
    ValueError : poles not in conjugate pairs, wrong count, repeated too often, or not placeable
    """
    A = np.array(A, dtype=float, ndmin=2)
    B = np.array(B, dtype=float, ndmin=2)
    if B.ndim == 2 and B.shape[0] == 1 and A.shape[0] != 1:  # a 1-D B is a column
        B = B.T
    poles = _valid_poles(A, B, np.atleast_1d(np.squeeze(np.asarray(poles))))
    u, z = s_qr(B, mode="full")
    rank_b = np.linalg.matrix_rank(B)
    u0 = u[:, :rank_b]
    u1 = u[:, rank_b:]
    z = z[:rank_b, :]
    if B.shape[0] == rank_b:  # as many inputs as states: X = I, K by least squares
        diag_poles = np.zeros(A.shape)
        idx = 0
        while idx < poles.shape[0]:
            p = poles[idx]
            diag_poles[idx, idx] = np.real(p)
            if ~np.isreal(p):
                diag_poles[idx, idx + 1] = -np.imag(p)
                diag_poles[idx + 1, idx + 1] = np.real(p)
                diag_poles[idx + 1, idx] = np.imag(p)
                idx += 1
            idx += 1
        gain = np.linalg.lstsq(B, diag_poles - A, rcond=-1)[0]
        return np.real(-gain)

    ker_pole, transfer = _initial_vectors(A, B, u1, poles)
    if rank_b > 1:  # otherwise there is nothing to optimize
        stop, cur_rtol = _yt_loop(ker_pole, transfer, poles, maxiter, rtol)
        if not stop and rtol > 0:
            warnings.warn("Convergence was not reached after maxiter iterations.\n"
                          f"You asked for a tolerance of {rtol}, we got {cur_rtol}.", stacklevel=2)
    # columns Re, Im of a complex pair become Re - i Im, Re + i Im
    transfer = transfer.astype(complex)
    idx = 0
    while idx < poles.shape[0] - 1:
        if ~np.isreal(poles[idx]):
            rel = transfer[:, idx].copy()
            img = transfer[:, idx + 1]
            transfer[:, idx] = rel - 1j * img
            transfer[:, idx + 1] = rel + 1j * img
            idx += 1
        idx += 1
    try:
        m = np.linalg.solve(transfer.T, np.dot(np.diag(poles), transfer.T)).T
        gain = np.linalg.solve(z, np.dot(u0.T, m - A))
    except np.linalg.LinAlgError as exc:
        raise ValueError("The poles you've chosen can't be placed. Check the controllability "
                         "matrix and try another set of poles") from exc
    return np.real(-gain)  # Kautsky et al. solve A + B K; the usual form is A - B K


def order_poles(poles: np.ndarray) -> np.ndarray:
    """Real poles sorted, then each complex pair (negative imaginary part first), sorted."""
    ordered = np.sort(poles[np.isreal(poles)])
    pairs = []
    for p in np.sort(poles[np.imag(poles) < 0]):
        if np.conj(p) in poles:
            pairs.extend((p, np.conj(p)))
    ordered = np.hstack((ordered, pairs))
    if poles.shape[0] != len(ordered):
        raise ValueError("Complex poles must come with their conjugates")
    return ordered


def _valid_poles(A: np.ndarray, B: np.ndarray, poles: np.ndarray) -> np.ndarray:
    if poles.ndim > 1:
        raise ValueError("Poles must be a 1D array like.")
    poles = order_poles(poles)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError("A must be square")
    if B.ndim != 2 or B.shape[0] != A.shape[0]:
        raise ValueError(f"B must have {A.shape[0]} rows")
    if len(poles) != A.shape[0]:
        raise ValueError(f"number of poles is {len(poles)} but you should provide {A.shape[0]}")
    r = np.linalg.matrix_rank(B)
    for p in poles:
        if sum(p == poles) > r:
            raise ValueError("at least one of the requested pole is repeated more than rank(B) times")
    return poles


def _initial_vectors(A, B, u1, poles) -> tuple[list[np.ndarray], np.ndarray]:
    """Orthonormal bases of the allowed eigenvectors per pole, and the starting X (sums of them)."""
    ker_pole: list[np.ndarray] = []
    columns = []
    skip_conjugate = False
    for j in range(B.shape[0]):
        if skip_conjugate:
            skip_conjugate = False
            continue
        pole_space_j = np.dot(u1.T, A - poles[j] * np.eye(B.shape[0])).T
        Q, _ = s_qr(pole_space_j, mode="full")
        ker_pole_j = Q[:, pole_space_j.shape[1]:]
        transfer_j = np.sum(ker_pole_j, axis=1)[:, np.newaxis]
        transfer_j = transfer_j / np.linalg.norm(transfer_j)
        if ~np.isreal(poles[j]):
            transfer_j = np.hstack([np.real(transfer_j), np.imag(transfer_j)])
            ker_pole.extend([ker_pole_j, ker_pole_j])
            skip_conjugate = True
        else:
            ker_pole.append(ker_pole_j)
        columns.append(transfer_j)
    transfer = columns[0]
    for col in columns[1:]:
        transfer = np.hstack((transfer, col))
    return ker_pole, transfer


def _knv0(ker_pole, transfer, j) -> None:
    """Kautsky-Nichols-Van Dooren method 0 on column j (YT's rule for a lone real pole)."""
    Q, _ = s_qr(np.delete(transfer, j, axis=1), mode="full")
    yj = np.dot(np.dot(ker_pole[j], ker_pole[j].T), Q[:, -1])
    if not np.allclose(yj, 0):
        transfer[:, j] = yj / np.linalg.norm(yj)


def _yt_real(ker_pole, Q, transfer, i, j) -> None:
    """YT section 6.1: update the columns of a pair of real poles."""
    u = Q[:, -2, np.newaxis]
    v = Q[:, -1, np.newaxis]
    m = np.dot(np.dot(ker_pole[i].T, np.dot(u, v.T) - np.dot(v, u.T)), ker_pole[j])
    um, sm, vm = np.linalg.svd(m)
    mu1, mu2 = um.T[:2, :, np.newaxis]
    nu1, nu2 = vm[:2, :, np.newaxis]
    stacked = np.vstack((transfer[:, i, np.newaxis], transfer[:, j, np.newaxis]))
    if not np.allclose(sm[0], sm[1]):
        ker_pole_mu_nu = np.vstack((np.dot(ker_pole[i], mu1), np.dot(ker_pole[j], nu1)))
    else:
        ker_pole_ij = np.vstack((np.hstack((ker_pole[i], np.zeros(ker_pole[i].shape))),
                                 np.hstack((np.zeros(ker_pole[j].shape), ker_pole[j]))))
        mu_nu = np.vstack((np.hstack((mu1, mu2)), np.hstack((nu1, nu2))))
        ker_pole_mu_nu = np.dot(ker_pole_ij, mu_nu)
    new = np.dot(np.dot(ker_pole_mu_nu, ker_pole_mu_nu.T), stacked)
    n = transfer[:, i].shape[0]
    if not np.allclose(new, 0):
        new = np.sqrt(2) * new / np.linalg.norm(new)
        transfer[:, i] = new[:n, 0]
        transfer[:, j] = new[n:, 0]
    else:
        transfer[:, i] = ker_pole_mu_nu[:n, 0]
        transfer[:, j] = ker_pole_mu_nu[n:, 0]


def _yt_complex(ker_pole, Q, transfer, i, j) -> None:
    """YT section 6.2: update the Re, Im columns of a complex pair."""
    ur = np.sqrt(2) * Q[:, -2, np.newaxis]
    ui = np.sqrt(2) * Q[:, -1, np.newaxis]
    u = ur + 1j * ui
    ker_pole_ij = ker_pole[i]
    m = np.dot(np.dot(np.conj(ker_pole_ij.T), np.dot(u, np.conj(u).T) - np.dot(np.conj(u), u.T)), ker_pole_ij)
    e_val, e_vec = np.linalg.eig(m)
    e_val_idx = np.argsort(np.abs(e_val))
    mu1 = e_vec[:, e_val_idx[-1], np.newaxis]
    mu2 = e_vec[:, e_val_idx[-2], np.newaxis]
    stacked = transfer[:, i, np.newaxis] + 1j * transfer[:, j, np.newaxis]
    if not np.allclose(np.abs(e_val[e_val_idx[-1]]), np.abs(e_val[e_val_idx[-2]])):
        ker_pole_mu = np.dot(ker_pole_ij, mu1)
    else:
        ker_pole_mu = np.dot(ker_pole_ij, np.hstack((mu1, mu2)))
    new = np.dot(np.dot(ker_pole_mu, np.conj(ker_pole_mu.T)), stacked)
    if not np.allclose(new, 0):
        new = new / np.linalg.norm(new)
        transfer[:, i] = np.real(new[:, 0])
        transfer[:, j] = np.imag(new[:, 0])
    else:
        transfer[:, i] = np.real(ker_pole_mu[:, 0])
        transfer[:, j] = np.imag(ker_pole_mu[:, 0])


def _update_order(poles: np.ndarray) -> np.ndarray:
    """The YT sweep: pairs (i, j) of columns to update, 0-based (IEEE edition, p. 1442)."""
    nb_real = poles[np.isreal(poles)].shape[0]
    hnb = nb_real // 2
    order: list[list] = [[nb_real], [1]] if nb_real > 0 else [[], []]
    r_comp = np.arange(nb_real + 1, len(poles) + 1, 2)
    lone = hnb == 0 and np.isreal(poles[0])

    def complex_pairs():
        order[0].extend(r_comp)
        order[1].extend(r_comp + 1)

    def lone_real():
        if lone:
            order[0].append(1)
            order[1].append(1)

    r_p = np.arange(1, hnb + nb_real % 2)  # step 1.a
    order[0].extend(2 * r_p)
    order[1].extend(2 * r_p + 1)
    complex_pairs()  # 1.b
    r_p = np.arange(1, hnb + 1)  # 1.c
    order[0].extend(2 * r_p - 1)
    order[1].extend(2 * r_p)
    lone_real()  # 1.d
    complex_pairs()
    for j in np.arange(2, hnb + nb_real % 2):  # 2.a
        for i in range(1, hnb + 1):
            order[0].append(i)
            order[1].append(i + j)
    lone_real()  # 2.b
    complex_pairs()
    for j in np.arange(2, hnb + nb_real % 2):  # 2.c
        for i in range(hnb + 1, nb_real + 1):
            idx_1 = i + j
            if idx_1 > nb_real:
                idx_1 = i + j - nb_real
            order[0].append(i)
            order[1].append(idx_1)
    lone_real()  # 2.d
    complex_pairs()
    for i in range(1, hnb + 1):  # 3.a
        order[0].append(i)
        order[1].append(i + hnb)
    lone_real()  # 3.b
    complex_pairs()
    return np.array(order).T - 1


def _yt_loop(ker_pole, transfer, poles, maxiter, rtol) -> tuple[bool, float]:
    """Sweep the YT updates until |det X| changes by less than rtol; returns (converged, last rtol)."""
    update_order = _update_order(poles)
    stop = False
    nb_try = 0
    cur_rtol = 0.0
    while nb_try < maxiter and not stop:
        det_before = np.abs(np.linalg.det(transfer))
        for i, j in update_order:
            if i == j:
                _knv0(ker_pole, transfer, i)
            else:
                Q, _ = s_qr(np.delete(transfer, (i, j), axis=1), mode="full")
                if np.isreal(poles[i]):
                    _yt_real(ker_pole, Q, transfer, i, j)
                else:
                    _yt_complex(ker_pole, Q, transfer, i, j)
        det_after = np.max((np.sqrt(np.spacing(1)), np.abs(np.linalg.det(transfer))))
        cur_rtol = np.abs((det_after - det_before) / det_after)
        if cur_rtol < rtol and det_after > np.sqrt(np.spacing(1)):
            stop = True
        nb_try += 1
    return stop, cur_rtol
