"""The 16-state model (poledrone.model.plant): equilibrium, linearization, pole rows, Euler's equations."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from poledrone.config.schema import PlantConfig
from poledrone.model.names import IDX, INPUT_NAMES, N_INPUTS, N_STATES, STATE_NAMES
from poledrone.model.plant import (
    PlantParams,
    dynamics,
    hover,
    jacobians,
    linearize,
    plant_vector,
)

DEFAULT = PlantConfig().params()
ODD = PlantConfig(mass=0.73, inertia=(2.1e-3, 4.4e-3, 6.7e-3), pole_length=0.63, gravity=9.69).params()


# --------------------------------------------------------------------------- helpers
def random_state(rng: np.random.Generator, plant: PlantParams, *, pole_frac: float = 0.3) -> np.ndarray:
    """A random state with moderate angles and |a|, |b| < pole_frac * L."""
    x = np.zeros(N_STATES)
    x[[0, 2, 4]] = rng.uniform(-2, 2, 3)
    x[[1, 3, 5]] = rng.uniform(-1, 1, 3)
    x[6:9] = rng.uniform(-0.5, 0.5, 3)
    x[9:12] = rng.uniform(-2, 2, 3)
    L = plant.pole_length
    x[[12, 14]] = rng.uniform(-pole_frac * L, pole_frac * L, 2)
    x[[13, 15]] = rng.uniform(-1, 1, 2)
    return x


def random_input(rng: np.random.Generator, plant: PlantParams) -> np.ndarray:
    return np.array([plant.mass * plant.gravity * rng.uniform(0.5, 1.5), *rng.uniform(-0.01, 0.01, 3)])


def central_difference(f, z0: np.ndarray, h: float) -> np.ndarray:
    cols = []
    for k in range(len(z0)):
        e = np.zeros_like(z0)
        e[k] = h
        cols.append((f(z0 + e) - f(z0 - e)) / (2 * h))
    return np.column_stack(cols)


def thesis_pole_rows(x: np.ndarray, acc: np.ndarray, L: float, g: float, *, iters: int = 200) -> tuple[float, float]:
    """The thesis's rows dx14/dt, dx16/dt of (3.12), algebraic loop solved by fixed-point iteration.

    ``acc`` = (dx2/dt, dx4/dt, dx6/dt): the drone accelerations (the thesis's -u1/m... terms
    with its T* = -m g are the physical accelerations, so they are used as they are).
    """
    x13, x14, x15, x16 = x[12], x[13], x[14], x[15]
    dx2, dx4, dx6 = acc
    zeta = np.sqrt(L**2 - x13**2 - x15**2)
    gz = g + dx6

    def row14(dx16):
        return (1.0 / ((L**2 - x15**2) * zeta**2)) * (
            -x13**4 * dx2
            - (L**2 - x15**2) ** 2 * dx2
            - 2 * x13**2 * (x14 * x15 * x16 + (-L**2 + x15**2) * dx2)
            + x13**3 * (x16**2 + x15 * dx16 - zeta * gz)
            + x13 * (-L**2 * x15 * dx16 + x15**3 * dx16 + x15**2 * (x14**2 - zeta * gz)
                     + L**2 * (-x14**2 - x16**2 + zeta * gz))
        )

    def row16(dx14):
        return (1.0 / ((L**2 - x13**2) * zeta**2)) * (
            -x15**4 * dx4
            - (L**2 - x13**2) ** 2 * dx4
            - 2 * x15**2 * (x13 * x14 * x16 + (-L**2 + x13**2) * dx4)
            + x15**3 * (x14**2 + x13 * dx14 - zeta * gz)
            + x15 * (-L**2 * x13 * dx14 + x13**3 * dx14 + x13**2 * (x16**2 - zeta * gz)
                     + L**2 * (-x14**2 - x16**2 + zeta * gz))
        )

    dx14 = dx16 = 0.0
    for _ in range(iters):  # the "memory block": contraction factor ~ (a b)^2 / ((L^2-a^2)(L^2-b^2))
        new14 = row14(dx16)
        new16 = row16(new14)
        if abs(new14 - dx14) + abs(new16 - dx16) < 1e-15:
            dx14, dx16 = new14, new16
            break
        dx14, dx16 = new14, new16
    return dx14, dx16


# --------------------------------------------------------------------------- equilibrium
def test_plant_vector_layout():
    # [m, Jx, Jy, Jz, L, g, m_p, l_c, I_p]: a massless point-mass pole has l_c = L, I_p = 0
    assert_allclose(plant_vector(ODD), [0.73, 2.1e-3, 4.4e-3, 6.7e-3, 0.63, 9.69, 0.0, 0.63, 0.0], rtol=0, atol=0)


@pytest.mark.parametrize("plant", [DEFAULT, ODD], ids=["default", "odd"])
def test_hover_is_equilibrium(plant):
    x_eq, u_eq = hover(plant)
    assert x_eq.shape == (N_STATES,) and u_eq.shape == (N_INPUTS,)
    assert_allclose(x_eq, np.zeros(N_STATES), rtol=0, atol=0)
    assert_allclose(u_eq, [plant.mass * plant.gravity, 0, 0, 0], rtol=1e-15, atol=0)
    assert u_eq[0] > 0  # positive-up thrust convention
    assert_allclose(dynamics(x_eq, u_eq, plant), np.zeros(N_STATES), rtol=0, atol=1e-12)


@pytest.mark.parametrize("position", [(1.0, -2.0, 3.5), (-40.0, 7.0, 0.25)])
def test_hover_at_any_position_is_equilibrium(position):
    x_eq, u_eq = hover(ODD, position=position)
    assert_allclose(x_eq[[IDX["x"], IDX["y"], IDX["z"]]], position, rtol=0, atol=0)
    assert_allclose(np.delete(x_eq, [0, 2, 4]), 0.0, rtol=0, atol=0)
    assert_allclose(dynamics(x_eq, u_eq, ODD), np.zeros(N_STATES), rtol=0, atol=1e-12)


def test_off_hover_thrust_is_not_equilibrium():
    x_eq, u_eq = hover(DEFAULT)
    xdot = dynamics(x_eq, u_eq * 1.1, DEFAULT)
    assert_allclose(xdot[IDX["vz"]], 0.1 * DEFAULT.gravity, rtol=1e-12)
    # the pole sees the drone's vertical acceleration only through a, b = 0: it stays upright
    assert_allclose(xdot[12:], 0.0, rtol=0, atol=1e-12)


def test_free_fall_with_zero_thrust():
    xdot = dynamics(np.zeros(N_STATES), np.zeros(N_INPUTS), DEFAULT)
    assert_allclose(xdot[IDX["vz"]], -DEFAULT.gravity, rtol=1e-15)


def test_tilted_thrust_direction():
    """Positive pitch tilts thrust towards +x; positive roll towards -y (thesis 3.5 with T = -u1)."""
    plant = DEFAULT
    T = 2.0
    x = np.zeros(N_STATES)
    x[IDX["pitch"]] = 0.2
    xdot = dynamics(x, np.array([T, 0, 0, 0]), plant)
    assert_allclose(xdot[IDX["vx"]], T / plant.mass * np.sin(0.2), rtol=1e-14)
    assert_allclose(xdot[IDX["vy"]], 0.0, atol=1e-14)
    x = np.zeros(N_STATES)
    x[IDX["roll"]] = 0.2
    xdot = dynamics(x, np.array([T, 0, 0, 0]), plant)
    assert_allclose(xdot[IDX["vy"]], -T / plant.mass * np.sin(0.2), rtol=1e-14)
    assert_allclose(xdot[IDX["vz"]], T / plant.mass * np.cos(0.2) - plant.gravity, rtol=1e-14)


# --------------------------------------------------------------------------- linearization
@pytest.mark.parametrize("plant", [DEFAULT, ODD], ids=["default", "odd"])
def test_linearize_matches_central_differences(plant):
    lin = linearize(plant)
    assert lin.A.shape == (16, 16) and lin.B.shape == (16, 4)
    x_eq, u_eq = hover(plant)
    assert_allclose(lin.x_eq, x_eq, rtol=0, atol=0)
    assert_allclose(lin.u_eq, u_eq, rtol=0, atol=0)
    h = 1e-5
    A_fd = central_difference(lambda x: dynamics(x, u_eq, plant), x_eq, h)
    B_fd = central_difference(lambda u: dynamics(x_eq, u, plant), u_eq, h)
    assert_allclose(lin.A, A_fd, rtol=1e-6, atol=1e-8)
    assert_allclose(lin.B, B_fd, rtol=1e-6, atol=1e-8)


def test_jacobians_at_random_states_match_central_differences():
    rng = np.random.default_rng(7)
    for _ in range(3):
        x0, u0 = random_state(rng, ODD), random_input(rng, ODD)
        A, B = jacobians(x0, u0, ODD)
        A_fd = central_difference(lambda x: dynamics(x, u0, ODD), x0, 1e-6)
        B_fd = central_difference(lambda u: dynamics(x0, u, ODD), u0, 1e-6)
        scale = max(1.0, np.abs(A).max())
        assert_allclose(A, A_fd, rtol=1e-6, atol=1e-7 * scale)
        assert_allclose(B, B_fd, rtol=1e-6, atol=1e-7 * max(1.0, np.abs(B).max()))


def test_pole_model_is_thesis_Ap_Bp():
    lin = linearize(ODD)
    A_p, B_p, C_p = lin.pole_model()
    g, L = ODD.gravity, ODD.pole_length
    A_thesis = np.array([[0, 1, 0, 0], [g / L, 0, 0, 0], [0, 0, 0, 1], [0, 0, g / L, 0]])
    B_thesis = np.array([[0, 0], [0, -g], [0, 0], [g, 0]])
    assert_allclose(A_p, A_thesis, rtol=1e-12, atol=1e-12)
    assert_allclose(B_p, B_thesis, rtol=1e-12, atol=1e-12)
    assert_allclose(C_p, [[1, 0, 0, 0], [0, 0, 1, 0]], rtol=0, atol=0)


def test_pole_rows_of_A_couple_only_through_drone_acceleration():
    """At hover: d(va)/dt = (g/L) a - d(vx)/dt, i.e. row va of A = (g/L) e_a - row vx of A."""
    lin = linearize(ODD)
    g, L = ODD.gravity, ODD.pole_length
    expect_va = -lin.A[IDX["vx"]].copy()
    expect_va[IDX["a"]] += g / L
    expect_vb = -lin.A[IDX["vy"]].copy()
    expect_vb[IDX["b"]] += g / L
    assert_allclose(lin.A[IDX["va"]], expect_va, rtol=1e-12, atol=1e-12)
    assert_allclose(lin.A[IDX["vb"]], expect_vb, rtol=1e-12, atol=1e-12)
    assert_allclose(lin.B[IDX["va"]], -lin.B[IDX["vx"]], rtol=0, atol=1e-12)


def test_B_matrix_rows():
    lin = linearize(ODD)
    m, (jx, jy, jz) = ODD.mass, ODD.inertia
    expected = np.zeros((16, 4))
    expected[5, 0] = 1.0 / m  # vz, positive with positive-up thrust
    expected[9, 1] = 1.0 / jx  # wx (SPEC §3: the thesis prints these one row lower)
    expected[10, 2] = 1.0 / jy  # wy
    expected[11, 3] = 1.0 / jz  # wz
    assert_allclose(lin.B, expected, rtol=1e-12, atol=1e-12)
    assert lin.B[IDX["vz"], 0] > 0
    assert STATE_NAMES[9:12] == ("wx", "wy", "wz")
    assert lin.input_names == INPUT_NAMES


def test_A_matrix_known_entries():
    lin = linearize(ODD)
    g = ODD.gravity
    A = lin.A
    for pos, vel in (("x", "vx"), ("y", "vy"), ("z", "vz"), ("a", "va"), ("b", "vb")):
        assert_allclose(A[IDX[pos], IDX[vel]], 1.0, rtol=1e-14)
    assert_allclose(A[IDX["vx"], IDX["pitch"]], g, rtol=1e-12)
    assert_allclose(A[IDX["vy"], IDX["roll"]], -g, rtol=1e-12)
    for ang, rate in (("roll", "wx"), ("pitch", "wy"), ("yaw", "wz")):
        assert_allclose(A[IDX[ang], IDX[rate]], 1.0, rtol=1e-14)
    # the full set of nonzero entries
    nz = {(int(i), int(j)) for i, j in zip(*np.nonzero(np.abs(A) > 1e-12))}
    expected = {(0, 1), (2, 3), (4, 5), (1, 7), (3, 6), (6, 9), (7, 10), (8, 11),
                (12, 13), (13, 12), (13, 7), (14, 15), (15, 14), (15, 6)}
    assert nz == expected


def test_linearization_is_position_independent():
    x_eq, u_eq = hover(ODD, position=(3.0, -1.0, 2.0))
    A, B = jacobians(x_eq, u_eq, ODD)
    lin = linearize(ODD)
    assert_allclose(A, lin.A, rtol=1e-14, atol=1e-14)
    assert_allclose(B, lin.B, rtol=1e-14, atol=1e-14)


# --------------------------------------------------------------------------- exact pole rows
def _pole_accelerations(x, u, plant):
    xdot = dynamics(x, u, plant)
    acc = xdot[[1, 3, 5]]
    a, va, b, vb = x[12:16]
    L = plant.pole_length
    zeta = np.sqrt(L**2 - a**2 - b**2)
    dzeta = -(a * va + b * vb) / zeta
    dda, ddb = xdot[13], xdot[15]
    ddzeta = -(a * dda + b * ddb + va**2 + vb**2 + dzeta**2) / zeta
    return xdot, acc, (a, va, b, vb, zeta, dzeta, dda, ddb, ddzeta)


@pytest.mark.parametrize("plant", [DEFAULT, ODD], ids=["default", "odd"])
def test_pole_rows_satisfy_the_rod_constraint(plant):
    """The mass's acceleration (drone + offset) is parallel to gravity + rod force along (a, b, zeta)."""
    rng = np.random.default_rng(11)
    g = plant.gravity
    for _ in range(25):
        x, u = random_state(rng, plant), random_input(rng, plant)
        xdot, (ax, ay, az), (a, va, b, vb, zeta, dzeta, dda, ddb, ddzeta) = _pole_accelerations(x, u, plant)
        scale = abs(a) * abs(az + ddzeta + g) + abs((ax + dda) * zeta) + 1.0
        assert_allclose((ax + dda) * zeta, a * (az + ddzeta + g), rtol=0, atol=1e-12 * scale)
        assert_allclose((ay + ddb) * zeta, b * (az + ddzeta + g), rtol=0, atol=1e-12 * scale)
        # rows 12, 14 are the rates themselves
        assert_allclose(xdot[[12, 14]], [va, vb], rtol=0, atol=0)


def test_rod_length_is_conserved_along_the_motion():
    """d^2/dt^2 (a^2 + b^2 + zeta(t)^2) = 0, with zeta's second derivative from finite differences in time."""
    rng = np.random.default_rng(5)
    plant = ODD
    L = plant.pole_length
    for _ in range(5):
        x, u = random_state(rng, plant), random_input(rng, plant)
        xdot = dynamics(x, u, plant)
        # second-order Taylor step of (a, b), then zeta from the constraint: its 2nd derivative
        # must match the formula used by the model.
        h = 1e-4
        ab = lambda t: x[[12, 14]] + t * x[[13, 15]] + 0.5 * t**2 * xdot[[13, 15]]  # noqa: E731
        zeta_of = lambda t: np.sqrt(L**2 - np.sum(ab(t) ** 2))  # noqa: E731
        ddzeta_fd = (zeta_of(h) - 2 * zeta_of(0) + zeta_of(-h)) / h**2
        *_, ddzeta = _pole_accelerations(x, u, plant)[2]
        assert_allclose(ddzeta_fd, ddzeta, rtol=1e-4, atol=1e-5)


def test_pole_rows_equal_thesis_algebraic_loop():
    """Rows 13 and 15 equal the thesis's (3.12) rows for dx14, dx16, loop solved by iteration."""
    rng = np.random.default_rng(2024)
    for plant in (DEFAULT, ODD):
        for _ in range(30):
            x, u = random_state(rng, plant), random_input(rng, plant)
            xdot = dynamics(x, u, plant)
            d14, d16 = thesis_pole_rows(x, xdot[[1, 3, 5]], plant.pole_length, plant.gravity)
            scale = 1.0 + np.abs(xdot[[13, 15]]).max()
            assert_allclose(xdot[13], d14, rtol=0, atol=1e-9 * scale)
            assert_allclose(xdot[15], d16, rtol=0, atol=1e-9 * scale)


def test_pole_linear_limit():
    """Small a, b, at rest: d(va)/dt = (g/L) a - acc_x, d(vb)/dt = (g/L) b - acc_y."""
    plant = ODD
    x = np.zeros(N_STATES)
    x[IDX["a"]], x[IDX["b"]] = 1e-7, -2e-7
    x[IDX["pitch"]] = 1e-7
    u = np.array([plant.mass * plant.gravity, 0, 0, 0])
    xdot = dynamics(x, u, plant)
    gl = plant.gravity / plant.pole_length
    assert_allclose(xdot[IDX["va"]], gl * 1e-7 - xdot[IDX["vx"]], rtol=1e-6)
    assert_allclose(xdot[IDX["vb"]], gl * -2e-7 - xdot[IDX["vy"]], rtol=1e-6)


# --------------------------------------------------------------------------- attitude
def test_euler_equations_gyroscopic_signs():
    plant = ODD
    jx, jy, jz = plant.inertia
    x = np.zeros(N_STATES)
    wx, wy, wz = 0.7, -1.3, 2.1
    x[IDX["wx"]], x[IDX["wy"]], x[IDX["wz"]] = wx, wy, wz
    u = np.array([plant.mass * plant.gravity, 0, 0, 0])
    xdot = dynamics(x, u, plant)
    assert_allclose(xdot[IDX["wx"]], (jy - jz) * wy * wz / jx, rtol=1e-13)
    assert_allclose(xdot[IDX["wy"]], (jz - jx) * wz * wx / jy, rtol=1e-13)
    assert_allclose(xdot[IDX["wz"]], (jx - jy) * wx * wy / jz, rtol=1e-13)
    # and only wy, wz nonzero: the x equation alone is excited
    x[IDX["wx"]] = 0.0
    xdot = dynamics(x, u, plant)
    assert_allclose(xdot[IDX["wx"]], (jy - jz) * wy * wz / jx, rtol=1e-13)
    assert_allclose(xdot[[IDX["wy"], IDX["wz"]]], 0.0, atol=1e-15)
    # same as J dw/dt = -w x J w + tau
    w = x[9:12]
    J = np.diag(plant.inertia)
    tau = np.array([1e-3, -2e-3, 5e-4])
    xdot = dynamics(x, np.array([1.0, *tau]), plant)
    assert_allclose(J @ xdot[9:12], -np.cross(w, J @ w) + tau, rtol=1e-13, atol=1e-18)


def test_rpy_kinematics():
    x = np.zeros(N_STATES)
    phi, theta = 0.3, -0.4
    x[IDX["roll"]], x[IDX["pitch"]] = phi, theta
    w = np.array([0.5, -0.2, 0.9])
    x[9:12] = w
    xdot = dynamics(x, np.array([5.0, 0, 0, 0]), DEFAULT)
    W = np.array([
        [1, np.sin(phi) * np.tan(theta), np.cos(phi) * np.tan(theta)],
        [0, np.cos(phi), -np.sin(phi)],
        [0, np.sin(phi) / np.cos(theta), np.cos(phi) / np.cos(theta)],
    ])
    assert_allclose(xdot[6:9], W @ w, rtol=1e-13)
