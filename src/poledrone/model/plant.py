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
the rod constraint: a 2x2 linear system, no algebraic loop.  With ``pole_mass = 0`` (the
default) the pole's reaction on the drone is neglected, as in the thesis's 3D model; with a
mass the drone feels the pole (:mod:`poledrone.model.pole`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .names import IDX, INPUT_NAMES, N_STATES, POLE_STATES, STATE_NAMES
from .pole import pole_params, rhs_coupled


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the flown (or design) plant.

    Attributes
    ----------
    mass : kg, the drone
    inertia : (3,) kg m^2, Jx, Jy, Jz
    pole_length : m, joint to the pole's end
    gravity : m/s^2
    pole_mass : kg, 0 = the thesis's massless pole (its reaction on the drone neglected)
    pole_kind : 'point_mass' (all mass at the end) or 'uniform_rod'
    """

    mass: float
    inertia: tuple[float, float, float]
    pole_length: float
    gravity: float
    pole_mass: float = 0.0
    pole_kind: str = "point_mass"

    @property
    def total_mass(self) -> float:
        """Drone and pole, kg."""
        return self.mass + self.pole_mass


def plant_vector(plant: PlantParams) -> np.ndarray:
    """Pack parameters for the compiled kernels.

    Returns
    -------
    p : (9,) array — [m kg, Jx, Jy, Jz kg m^2, L m, g m/s^2, m_p kg, l_c m, I_p kg m^2]
        (:data:`poledrone.model.pole.PARAM_NAMES`)
    """
    jx, jy, jz = plant.inertia
    l_c, i_p = pole_params(plant.pole_kind, plant.pole_mass, plant.pole_length)
    return np.array([plant.mass, jx, jy, jz, plant.pole_length, plant.gravity, plant.pole_mass, l_c, i_p])


def dynamics(x: np.ndarray, u: np.ndarray, plant: PlantParams, *, force=None) -> np.ndarray:
    """Nonlinear model dx/dt = f(x, u).

    Parameters
    ----------
    x : (16,) array — m, m/s, rad, rad/s (see module docstring)
    u : (4,) array — thrust N (positive up), torques N m
    plant : physical parameters
    force : (3,) array or None — external inertial force on the drone (wind), N

    Returns
    -------
    xdot : (16,) array
    """
    x = np.asarray(x)
    u = np.asarray(u)
    out = np.zeros(N_STATES, dtype=np.result_type(x, u, float))
    f_ext = np.zeros(3) if force is None else np.asarray(force, float)
    rhs_coupled(x, u, plant_vector(plant), f_ext, out)
    return out


def hover(plant: PlantParams, *, position: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Hover equilibrium (thesis 3.4.2): any position, everything else zero, T* = (m + m_p) g.

    Returns
    -------
    x_eq : (16,) array
    u_eq : (4,) array — [(m + m_p) g N, 0, 0, 0]
    """
    x_eq = np.zeros(N_STATES)
    x_eq[[IDX["x"], IDX["y"], IDX["z"]]] = position
    u_eq = np.array([plant.total_mass * plant.gravity, 0.0, 0.0, 0.0])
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
