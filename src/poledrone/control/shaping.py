"""Frequency-shaping filters of the FS-LQR (thesis 4.44-4.45) as state-space blocks.

Each configured weight becomes a SISO realization (A_i, B_i, C_i, D_i).  The bank
stacks them: ``dz_q/dt = A_q z_q + B_q e``, ``y_p = C_q z_q + D_q e`` over the 16 state
errors, and ``dz_r/dt = A_r z_r + B_r du``, ``u_p = C_r z_r + D_r du`` over the 4 inputs.
The realization is free (docs/model.md): closed-loop trajectories from zero filter states and
the closed-loop eigenvalues do not depend on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.names import INPUT_NAMES, STATE_NAMES
from ..config.weights import (
    IntegratorWeight,
    LeadWeight,
    ResonatorIntegratorWeight,
    ResonatorWeight,
    TfWeight,
)


@dataclass(frozen=True)
class Filter:
    """One SISO weight P(s) = C (sI - A)^-1 B + D; ``state_names`` label its states."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: float
    state_names: tuple[str, ...]

    @property
    def order(self) -> int:
        return self.A.shape[0]

    def frequency_response(self, omega: np.ndarray) -> np.ndarray:
        """P(j omega) for omega (K,) rad/s; returns (K,) complex."""
        out = np.full(omega.shape, self.D, dtype=complex)
        eye = np.eye(self.order)
        for k, w in enumerate(omega):
            if self.order:
                out[k] += (self.C @ np.linalg.solve(1j * w * eye - self.A, self.B)).item()
        return out


def _ss(A, B, C, D, names) -> Filter:
    return Filter(np.atleast_2d(np.asarray(A, float)), np.asarray(B, float).reshape(-1, 1),
                  np.asarray(C, float).reshape(1, -1), float(D), tuple(names))


def weight_filter(weight, *, name: str) -> Filter:
    """Realize one configured weight (a number or a filter model) for signal ``name``."""
    if isinstance(weight, float | int):
        return _ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), float(weight), ())
    if isinstance(weight, ResonatorWeight):
        g, w = weight.resonator.gain, weight.resonator.omega
        return _ss([[0.0, 1.0], [-w * w, 0.0]], [0.0, 1.0], [g, 0.0], 0.0, (f"{name}_res1", f"{name}_res2"))
    if isinstance(weight, IntegratorWeight):
        return _ss([[0.0]], [1.0], [weight.integrator.gain], 0.0, (f"{name}_int",))
    if isinstance(weight, ResonatorIntegratorWeight):
        p = weight.resonator_integrator
        A = [[0.0, 1.0, 0.0], [-p.omega**2, 0.0, 0.0], [0.0, 0.0, 0.0]]
        return _ss(A, [0.0, 1.0, 1.0], [p.gain, 0.0, p.integral_gain], 0.0,
                   (f"{name}_res1", f"{name}_res2", f"{name}_int"))
    if isinstance(weight, LeadWeight):
        zt, pt = weight.lead.zero_tau, weight.lead.pole_tau
        # (zt s + 1)/(pt s + 1) = zt/pt + (1 - zt/pt)/(pt s + 1)
        return _ss([[-1.0 / pt]], [1.0], [(1.0 - zt / pt) / pt], zt / pt, (f"{name}_lead",))
    if isinstance(weight, TfWeight):
        A, B, C, D = tf2ss(weight.tf.num, weight.tf.den)
        if not np.trim_zeros(np.asarray(weight.tf.den, float), "f")[1:].size:
            # a constant num/den is a number weight: tf2ss's dummy state (A = B = C = 0) would be an
            # uncontrollable mode at s = 0, and no design could be stabilizable
            return _ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), D, ())
        return _ss(A, B, C, D, tuple(f"{name}_tf{k + 1}" for k in range(A.shape[0])))
    raise TypeError(f"unknown weight {weight!r}")


def tf2ss(num, den) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Controllable canonical realization of a proper SISO num(s)/den(s), as ``scipy.signal.tf2ss``.

    The same arithmetic as scipy's (which would import all of ``scipy.signal``): num and den
    divided by den[0], numerator coefficients <= 1e-14 in magnitude stripped from the front,
    A = [-den[1:]; I 0], B = e_1, C = num[1:] - num[0] den[1:], D = num[0] (num padded to
    den's length).  A constant den gives scipy's one zero state (A = B = C = 0).

    Parameters
    ----------
    num, den : coefficient lists, highest power first; den[0] != 0, len(num) <= len(den)
        after stripping

    Returns
    -------
    A : (n, n), B : (n, 1), C : (1, n), D : float, with n = max(len(den) - 1, 1)
    """
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    num, den = num / den[0], den / den[0]
    lead = 0
    while lead < num.size - 1 and abs(num[lead]) <= 1e-14:
        lead += 1
    num = num[lead:]
    if num.size > den.size:
        raise ValueError("Improper transfer function. `num` is longer than `den`.")
    num = np.concatenate([np.zeros(den.size - num.size), num])
    if den.size == 1:
        return np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), float(num[0])
    n = den.size - 1
    A = np.vstack([-den[np.newaxis, 1:], np.eye(n - 1, n)])
    B = np.eye(n, 1)
    C = num[np.newaxis, 1:] - num[0] * den[np.newaxis, 1:]
    return A, B, C, float(num[0])


@dataclass(frozen=True)
class FilterBank:
    """Stacked state filters (q) and input filters (r).

    Attributes
    ----------
    A_q : (n_q, n_q), B_q : (n_q, 16), C_q : (16, n_q), D_q : (16, 16)
    A_r : (n_r, n_r), B_r : (n_r, 4), C_r : (4, n_r), D_r : (4, 4)
    """

    A_q: np.ndarray
    B_q: np.ndarray
    C_q: np.ndarray
    D_q: np.ndarray
    A_r: np.ndarray
    B_r: np.ndarray
    C_r: np.ndarray
    D_r: np.ndarray
    q_names: tuple[str, ...]
    r_names: tuple[str, ...]
    state_filters: tuple[Filter, ...]
    input_filters: tuple[Filter, ...]


def _stack(filters: list[Filter]) -> tuple[np.ndarray, ...]:
    """The filters side by side: A block diagonal, one input and one output per filter."""
    n_sig = len(filters)
    n = sum(f.order for f in filters)
    A = np.zeros((n, n))
    B = np.zeros((n, n_sig))
    C = np.zeros((n_sig, n))
    k = 0
    for i, f in enumerate(filters):
        A[k:k + f.order, k:k + f.order] = f.A
        B[k:k + f.order, i] = f.B[:, 0]
        C[i, k:k + f.order] = f.C[0]
        k += f.order
    D = np.diag([f.D for f in filters])
    return A, B, C, D


def filter_bank(*, state_weights: dict, input_weights: dict) -> FilterBank:
    """Build the bank from the FS-LQR config's weights (all 16 states, all 4 inputs)."""
    qf = [weight_filter(state_weights[s], name=s) for s in STATE_NAMES]
    rf = [weight_filter(input_weights[u], name=u) for u in INPUT_NAMES]
    A_q, B_q, C_q, D_q = _stack(qf)
    A_r, B_r, C_r, D_r = _stack(rf)
    return FilterBank(
        A_q=A_q, B_q=B_q, C_q=C_q, D_q=D_q, A_r=A_r, B_r=B_r, C_r=C_r, D_r=D_r,
        q_names=tuple(n for f in qf for n in f.state_names),
        r_names=tuple(n for f in rf for n in f.state_names),
        state_filters=tuple(qf), input_filters=tuple(rf),
    )
