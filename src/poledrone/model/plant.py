"""The 16-state pole-balancing quadcopter (thesis eq. 3.12) and its hover linearization.

Conventions
-----------
State ``x`` (16,): x, vx, y, vy, z, vz (m, m/s, inertial), roll, pitch, yaw (rad, RPY),
wx, wy, wz (rad/s, body rates), a, va, b, vb (m, m/s: horizontal offset of the pole's
point mass from the drone's CoM and its rate).
Input ``u`` (4,): thrust (N), tau_x, tau_y, tau_z (N m).

Thrust sign: **thrust is positive upwards**, ``T = m g`` at hover, so
``m dV/dt = -m g e3 + R T e3``.  The thesis writes ``-R T e3`` with ``T* = -m g``;
the closed loop is the same (an LQR result does not depend on an input's sign).

Rotational dynamics use Euler's equations ``J dw/dt = -w x J w + tau`` (the thesis's
printed (3.8) has the gyroscopic signs flipped; see docs/model.md).  The pole rows are solved exactly from
the rod constraint: a 2x2 linear system, no algebraic loop.  The pole's reaction
on the drone is neglected, as in the thesis's 3D model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .names import IDX, INPUT_NAMES, N_STATES, POLE_STATES, STATE_NAMES


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the flown (or design) plant.

    Attributes
    ----------
    mass : kg, the drone
    inertia : (3,) kg m^2, Jx, Jy, Jz
    pole_length : m, joint to the pole's end
    gravity : m/s^2
    """

    mass: float
    inertia: tuple[float, float, float]
    pole_length: float
    gravity: float


def plant_vector(plant: PlantParams) -> np.ndarray:
    """Pack parameters for the compiled kernels.

    Returns
    -------
    p : (6,) array — [m kg, Jx, Jy, Jz kg m^2, L m, g m/s^2]
    """
    jx, jy, jz = plant.inertia
    return np.array([plant.mass, jx, jy, jz, plant.pole_length, plant.gravity])


def rhs(x, u, p, out):
    """Write f(x, u) into ``out``; plain scalar code so numba can compile it too.

    Parameters
    ----------
    x : (16,) array — state (real or complex: the complex step differentiates it)
    u : (4,) array — thrust N (positive up), torques N m
    p : (6,) array — see :func:`plant_vector`
    out : (16,) array — receives dx/dt
    """
    m, jx, jy, jz, length, g = p[0], p[1], p[2], p[3], p[4], p[5]
    phi, theta, psi = x[6], x[7], x[8]
    wx, wy, wz = x[9], x[10], x[11]
    a, va, b, vb = x[12], x[13], x[14], x[15]
    thrust = u[0]
    cphi, sphi = np.cos(phi), np.sin(phi)
    cth, sth = np.cos(theta), np.sin(theta)
    cpsi, spsi = np.cos(psi), np.sin(psi)

    acc_x = thrust / m * (cphi * sth * cpsi + sphi * spsi)
    acc_y = thrust / m * (cphi * sth * spsi - sphi * cpsi)
    acc_z = thrust / m * (cphi * cth) - g
    out[0] = x[1]
    out[1] = acc_x
    out[2] = x[3]
    out[3] = acc_y
    out[4] = x[5]
    out[5] = acc_z
    # RPY kinematics (thesis 3.7)
    out[6] = wx + sth / cth * (wy * sphi + wz * cphi)
    out[7] = wy * cphi - wz * sphi
    out[8] = (wy * sphi + wz * cphi) / cth
    # Euler's equations
    out[9] = (u[1] + (jy - jz) * wy * wz) / jx
    out[10] = (u[2] + (jz - jx) * wz * wx) / jy
    out[11] = (u[3] + (jx - jy) * wx * wy) / jz
    # Pole: point mass on a rod of length L, solved from the constraint (docs/model.md)
    zeta2 = length * length - a * a - b * b
    zeta = np.sqrt(zeta2)
    dzeta = -(a * va + b * vb) / zeta
    s2 = va * va + vb * vb + dzeta * dzeta
    gz = acc_z + g
    m11 = zeta2 + a * a
    m12 = a * b
    m22 = zeta2 + b * b
    r1 = a * zeta * gz - acc_x * zeta2 - a * s2
    r2 = b * zeta * gz - acc_y * zeta2 - b * s2
    det = zeta2 * length * length  # = m11 m22 - m12^2, exactly, without the cancellation
    out[12] = va
    out[13] = (m22 * r1 - m12 * r2) / det
    out[14] = vb
    out[15] = (m11 * r2 - m12 * r1) / det


def dynamics(x: np.ndarray, u: np.ndarray, plant: PlantParams) -> np.ndarray:
    """Nonlinear model dx/dt = f(x, u).

    Parameters
    ----------
    x : (16,) array — m, m/s, rad, rad/s (see module docstring)
    u : (4,) array — thrust N (positive up), torques N m
    plant : physical parameters

    Returns
    -------
    xdot : (16,) array
    """
    x = np.asarray(x)
    u = np.asarray(u)
    out = np.zeros(N_STATES, dtype=np.result_type(x, u, float))
    rhs(x, u, plant_vector(plant), out)
    return out


def hover(plant: PlantParams, *, position: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Hover equilibrium (thesis 3.4.2): any position, everything else zero, T* = m g.

    Returns
    -------
    x_eq : (16,) array
    u_eq : (4,) array — [m g N, 0, 0, 0]
    """
    x_eq = np.zeros(N_STATES)
    x_eq[[IDX["x"], IDX["y"], IDX["z"]]] = position
    u_eq = np.array([plant.mass * plant.gravity, 0.0, 0.0, 0.0])
    return x_eq, u_eq


def jacobians(x: np.ndarray, u: np.ndarray, plant: PlantParams, *, step: float = 1e-20) -> tuple[np.ndarray, np.ndarray]:
    """A = df/dx and B = df/du by the complex step (exact to rounding, no cancellation).

    Returns
    -------
    A : (16, 16) array
    B : (16, 4) array
    """
    n, m = len(x), len(u)
    jac = np.zeros((N_STATES, n + m))
    z0 = np.concatenate([np.asarray(x, float), np.asarray(u, float)]).astype(complex)
    for k in range(n + m):
        z = z0.copy()
        z[k] += 1j * step
        jac[:, k] = dynamics(z[:n], z[n:], plant).imag / step
    return jac[:, :n], jac[:, n:]


@dataclass(frozen=True)
class LinearModel:
    """The hover linearization d(dx)/dt = A dx + B du.

    Attributes
    ----------
    A : (16, 16) array
    B : (16, 4) array
    x_eq : (16,) array — hover state (origin)
    u_eq : (4,) array — hover input, thrust m g N
    """

    A: np.ndarray
    B: np.ndarray
    x_eq: np.ndarray
    u_eq: np.ndarray
    state_names: tuple[str, ...] = STATE_NAMES
    input_names: tuple[str, ...] = INPUT_NAMES

    def pole_model(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The thesis's pole subsystem (4.3), cut out of A.

        Returns
        -------
        A_p : (4, 4) array — rows/cols a, va, b, vb
        B_p : (4, 2) array — inputs roll, pitch (rad)
        C_p : (2, 4) array — measures a and b
        """
        rows = [IDX[s] for s in POLE_STATES]
        A_p = self.A[np.ix_(rows, rows)]
        B_p = self.A[np.ix_(rows, [IDX["roll"], IDX["pitch"]])]
        C_p = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
        return A_p, B_p, C_p


def linearize(plant: PlantParams) -> LinearModel:
    """Linearize the model at hover (complex-step Jacobians; never hand-copied)."""
    x_eq, u_eq = hover(plant)
    A, B = jacobians(x_eq, u_eq, plant)
    return LinearModel(A=A, B=B, x_eq=x_eq, u_eq=u_eq)
