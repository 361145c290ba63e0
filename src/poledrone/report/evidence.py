"""Measurements behind the thesis report: the linear closed loop and the runs' windows.

The linear closed loop is the one the simulator flies, linearized at hover: plant
``dx/dt = A x + B du`` (the design's hover linearization), controller
``dc/dt = Ac c + Bc e``, ``du = Cc c + Dc e`` (``Design.controller_ss``), with the error
``e = x - r``: the reference ``r`` sets the position rows only, velocity references are
zero (as in the thesis's Simulink scheme).  From it:

- :func:`reference_response`: ``T(s)`` from ``x_ref`` to ``x`` (optionally feeding the
  velocity reference ``vx_ref = s x_ref`` too), at any complex ``s``;
- :func:`transmission_zeros`: the zeros of that SISO channel (Rosenbrock pencil, decoupling
  zeros at closed-loop poles removed);
- :func:`force_offset_gain`: the steady position offset per newton of a constant force on the
  drone (3 x 3, m/N).  At hover a force F on the drone changes its acceleration exactly as the
  thrust vector ``T R e3`` does: ``F_z`` like a thrust change, ``F_x`` like a pitch of
  ``F_x / T*`` and ``F_y`` like a roll of ``-F_y / T*`` (T* the hover thrust), so its input
  columns are read off the linearization, not re-derived.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..control.design import Design
from ..experiment import RunOutcome
from ..model.names import IDX, N_STATES

AXES = ("x", "y", "z")
VELOCITY = {"x": "vx", "y": "vy", "z": "vz"}


def closed_loop(design: Design) -> np.ndarray:
    """State matrix of the linear closed loop, states [x (16); c (n_c)].

    Returns
    -------
    A_cl : (16 + n_c, 16 + n_c) array
    """
    A, B = design.linear.A, design.linear.B
    Ac, Bc, Cc, Dc = design.controller_ss()
    return np.block([[A + B @ Dc, B @ Cc], [Bc, Ac]])


def _error_input(design: Design, state: str) -> np.ndarray:
    """Closed-loop input column of a reference on ``state`` (it enters as e = x - r)."""
    B = design.linear.B
    _, Bc, _, Dc = design.controller_ss()
    unit = np.zeros(N_STATES)
    unit[IDX[state]] = 1.0
    return np.concatenate([-B @ Dc @ unit, -Bc @ unit])


def _output_row(design: Design, state: str) -> np.ndarray:
    row = np.zeros(closed_loop(design).shape[0])
    row[IDX[state]] = 1.0
    return row


def reference_response(design: Design, s: complex, *, axis: str = "x", velocity_reference: bool = False) -> complex:
    """T(s) from the position reference of ``axis`` to the position ``axis``.

    Parameters
    ----------
    s : complex frequency, rad/s (``1j * omega`` for the frequency response)
    velocity_reference : also feed ``v_ref = s x_ref`` on the velocity row (the thesis feeds zero)
    """
    A_cl = closed_loop(design)
    b = _error_input(design, axis)
    if velocity_reference:
        b = b + s * _error_input(design, VELOCITY[axis])
    x = np.linalg.solve(s * np.eye(A_cl.shape[0]) - A_cl, b)
    return complex(_output_row(design, axis) @ x)


def transmission_zeros(design: Design, *, axis: str = "x") -> np.ndarray:
    """Zeros of ``x_ref -> x`` (position reference only), complex, sorted by real part.

    The finite generalized eigenvalues of the Rosenbrock pencil ``[[A_cl, b], [c, 0]]``;
    those that coincide with a closed-loop pole (to 1e-6 relative) are decoupling zeros of
    modes the channel does not see, and are dropped.
    """
    A_cl = closed_loop(design)
    n = A_cl.shape[0]
    M = np.block([[A_cl, _error_input(design, axis)[:, None]], [_output_row(design, axis)[None, :], np.zeros((1, 1))]])
    E = np.zeros((n + 1, n + 1))
    E[:n, :n] = np.eye(n)
    z = scipy.linalg.eigvals(M, E)
    z = z[np.isfinite(z)]
    poles = np.linalg.eigvals(A_cl)
    keep = [v for v in z if np.min(np.abs(poles - v)) > 1e-6 * max(1.0, abs(v))]
    return np.array(sorted(keep, key=lambda v: (v.real, v.imag)), complex)


def right_half_plane_real_zero(design: Design, *, axis: str = "x") -> float:
    """The real zero of ``x_ref -> x`` with positive real part (NaN if there is none)."""
    z = transmission_zeros(design, axis=axis)
    real = [v.real for v in z if v.real > 0 and abs(v.imag) <= 1e-9 * max(1.0, abs(v))]
    return max(real) if real else math.nan


def force_inputs(design: Design) -> np.ndarray:
    """Plant input columns of a force [F_x, F_y, F_z] (N) on the drone at hover.

    Returns
    -------
    B_F : (16, 3) array — per newton
    """
    A, B, thrust = design.linear.A, design.linear.B, design.linear.u_eq[0]
    return np.column_stack([A[:, IDX["pitch"]] / thrust, -A[:, IDX["roll"]] / thrust, B[:, 0]])


def force_offset_gain(design: Design) -> np.ndarray:
    """Steady-state position offset per newton of constant force, G(0) (3, 3) m/N.

    Row i: offset of x, y, z; column j: force along x, y, z.  Zero in a column means the
    loop rejects a constant force along that axis.
    """
    A_cl = closed_loop(design)
    B_F = np.vstack([force_inputs(design), np.zeros((A_cl.shape[0] - N_STATES, 3))])
    steady = np.linalg.solve(A_cl, -B_F)
    return steady[[IDX[a] for a in AXES], :]


def slowest_mode(design: Design) -> complex:
    """The closed-loop eigenvalue closest to the imaginary axis."""
    return complex(design.closed_loop_poles[0])


def slowest_real_mode(design: Design) -> complex:
    """The slowest real closed-loop eigenvalue (an integrator's mode), NaN if none is real."""
    p = design.closed_loop_poles
    real = [v for v in p if abs(v.imag) <= 1e-9 * max(1.0, abs(v))]
    return complex(real[0]) if real else complex(math.nan)


def allpass_phase_deg(zero: float, omega: float) -> float:
    """Phase of (z - s)/(z + s) at s = j omega, deg: what a right-half-plane zero z costs."""
    return -2.0 * math.degrees(math.atan2(omega, zero))


# --------------------------------------------------------------------------- runs
@dataclass(frozen=True)
class WindowStats:
    """Tracking error of a circle run over successive windows."""

    window: float             # s
    starts: np.ndarray        # (W,) s
    rms_error: np.ndarray     # (W,) m
    mean_radius: np.ndarray   # (W,) m
    decay_rate: np.ndarray    # (W-1,) 1/s, log(rms[k+1]/rms[k]) / window


def window_stats(outcome: RunOutcome, *, window: float) -> WindowStats:
    """Split a circle run into windows of ``window`` s and measure each."""
    r = outcome.result
    ref = outcome.config.reference
    pos = r.states[:, [IDX[a] for a in AXES]]
    err = np.linalg.norm(pos - r.reference, axis=1)
    radius = np.hypot(pos[:, 0] - ref.center[0], pos[:, 1] - ref.center[1])
    n = int(round(window / outcome.config.simulation.dt))
    w = len(err) // n
    rms = np.array([math.sqrt(np.mean(err[k * n:(k + 1) * n] ** 2)) for k in range(w)])
    mean_r = np.array([np.mean(radius[k * n:(k + 1) * n]) for k in range(w)])
    return WindowStats(window=window, starts=np.arange(w) * window, rms_error=rms, mean_radius=mean_r,
                       decay_rate=np.log(rms[1:] / rms[:-1]) / window)


def window_offset(outcome: RunOutcome) -> np.ndarray:
    """Mean position error x - x_ref, y - y_ref, z - z_ref over the evaluation window, (3,) m."""
    r = outcome.result
    win = r.time >= outcome.config.simulation.window_start - 1e-12
    err = r.states[:, [IDX[a] for a in AXES]] - r.reference
    return err[win].mean(axis=0) if np.any(win) else np.full(3, math.nan)


def mean_window_thrust(outcome: RunOutcome) -> float:
    """Mean thrust over the evaluation window, N."""
    r = outcome.result
    win = r.time >= outcome.config.simulation.window_start - 1e-12
    return float(np.mean(r.inputs[win, 0])) if np.any(win) else math.nan
