"""The pole with mass (poledrone.model.pole): the thesis's 2D loop form, the centre-of-mass law,
free-fall energy, the massless limit equal to the thesis's 3D model bit for bit, impulses."""

from __future__ import annotations

import types

import numba
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.spatial.transform import Rotation

import poledrone.model.pole as rp
from _thesis_rhs import rhs as frozen_rhs
from poledrone.model.plant import PlantParams, dynamics, plant_vector
from poledrone.sim.blocks import plant_rhs
from poledrone.sim.kernel import _impulse_jump
from poledrone.sim.trig import cos_sin


# the kernel's own compiled model and impulse jump (compiling the model's functions here again, with
# other flags, would share numba's cache entries with the kernel's and could replace its build)
rhs_lanes_nb = plant_rhs


def rhs_coupled_nb(x, u, p, fe, out):
    """rhs_coupled through the compiled lane code (the kernel's), one lane."""
    one = np.uint64(1)
    trig = np.empty((rp.N_TRIG, 1), x.dtype)
    rhs_lanes_nb(x[:, None], u[:, None], p[:, None], fe[:, None], out[:, None], trig, one - one, one)


IMPLS = {"python": rp.rhs_coupled, "numba": rhs_coupled_nb}


def kernel_trig(func):
    """``func`` with its ``np.cos`` and ``np.sin`` the compiled kernel's (poledrone.sim.trig): a
    module standing in for numpy, the rest of numpy passed through."""
    shim = types.ModuleType("numpy_with_kernel_trig")
    shim.__dict__.update({k: getattr(np, k) for k in dir(np) if not k.startswith("__")})
    shim.cos = numba.njit(lambda v: cos_sin(v)[0])
    shim.sin = numba.njit(lambda v: cos_sin(v)[1])
    return types.FunctionType(func.__code__, {**func.__globals__, "np": shim}, func.__name__)

M, JXYZ, L, G = 0.5, (3.2e-3, 3.2e-3, 5.5e-3), 1.0, 9.81
E3 = np.array([0.0, 0.0, 1.0])


def f(x, u, p, fe, impl=rhs_coupled_nb):
    x = np.asarray(x)
    u = np.asarray(u)
    out = np.zeros(16, dtype=np.result_type(x, u, float))
    impl(x, u, np.asarray(p, float), np.asarray(fe, float), out)
    return out


def random_state(rng, length=L):
    x = np.zeros(16)
    x[[0, 2, 4]] = rng.uniform(-2, 2, 3)
    x[[1, 3, 5]] = rng.uniform(-2, 2, 3)
    x[6:9] = rng.uniform(-1, 1, 3)  # |angles| < 1 rad
    x[9:12] = rng.uniform(-3, 3, 3)
    x[[12, 14]] = rng.uniform(-0.6, 0.6, 2) * length  # |a|, |b| < 0.6 L
    x[[13, 15]] = rng.uniform(-1.5, 1.5, 2)
    return x


def random_input(rng):
    return np.array([rng.uniform(0, 15), *rng.uniform(-0.1, 0.1, 3)])


def thrust_force(x, thrust):
    """R(roll, pitch, yaw) T e3, R = Rz(yaw) Ry(pitch) Rx(roll) (scipy, independent of the code)."""
    rot = Rotation.from_euler("ZYX", [x[8], x[7], x[6]]).as_matrix()
    return rot @ (thrust * E3)


def pole_kinematics(x, length):
    """rho (3,), J (3,2), rho' (3,), Jdot q' (3,) — computed independently of poledrone.model.pole."""
    a, va, b, vb = x[12], x[13], x[14], x[15]
    zeta = np.sqrt(length**2 - a * a - b * b)
    dzeta = -(a * va + b * vb) / zeta
    jac = np.array([[1, 0], [0, 1], [-a / zeta, -b / zeta]])
    rho = np.array([a, b, zeta])
    drho = np.array([va, vb, dzeta])
    # zeta'' = -(a a'' + b b'' + va^2 + vb^2 + zeta'^2)/zeta
    jdot_q = np.array([0.0, 0.0, -(va * va + vb * vb + dzeta * dzeta) / zeta])
    return rho, jac, drho, jdot_q


# ---------------------------------------------------------------- m_p = 0: bitwise rhs


def test_an_integer_state_is_a_real_state():
    """dynamics of an integer-typed state (a list of ints) equals that of the same state in floats."""
    plant = PlantParams(0.5, JXYZ, L, G)
    x, u = [0] * 6 + [1] + [0] * 9, [5, 0, 0, 0]
    assert_array_equal(dynamics(x, u, plant), dynamics(np.array(x, float), np.array(u, float), plant))
    assert_allclose(dynamics(x, u, plant)[3], -5 / 0.5 * np.sin(1.0), rtol=1e-15)  # roll tilts the thrust to -y


@pytest.mark.parametrize("impl", ["python", "numba"])
def test_massless_is_bitwise_rhs(impl):
    rng = np.random.default_rng(1)
    p6 = np.array([M, *JXYZ, L, G])
    p9 = np.concatenate([p6, [0.0, L, 0.0]])
    refs = [("frozen", frozen_rhs)]
    ref_impls = {name: (numba.njit(error_model="numpy")(kernel_trig(r)) if impl == "numba" else r) for name, r in refs}
    for _ in range(50):
        x, u = random_state(rng), random_input(rng)
        got = f(x, u, p9, np.zeros(3), IMPLS[impl])
        for name, ref in ref_impls.items():
            want = np.zeros(16)
            ref(x, u, p6, want)
            assert_array_equal(got, want, err_msg=f"{impl} vs {name} rhs")


def test_massless_wind_adds_to_drone_acceleration():
    rng = np.random.default_rng(2)
    p9 = rp.coupled_params(M, JXYZ, L, G, 0.0)
    for _ in range(20):
        x, u, fe = random_state(rng), random_input(rng), rng.uniform(-3, 3, 3)
        out = f(x, u, p9, fe)
        acc = (thrust_force(x, u[0]) + fe) / M - G * E3
        assert_allclose(out[[1, 3, 5]], acc, rtol=1e-13, atol=1e-13)
        # the pole rows of rhs with those accelerations: tip specific force along the rod
        rho, jac, _, jdq = pole_kinematics(x, L)
        rho_dd = jac @ out[[13, 15]] + jdq
        assert_allclose(jac.T @ (rho_dd + acc + G * E3), 0.0, atol=1e-11)


# ---------------------------------------------------------------- independent 5x5 solve


@pytest.mark.parametrize("kind", ["point_mass", "uniform_rod"])
def test_matches_direct_5x5_solve_of_lagrange_equations(kind):
    """The Lagrange equations (poledrone.model.pole) assembled as a 5x5 system and solved with LAPACK."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        m_p = rng.uniform(0.01, 1.0)
        p = rp.coupled_params(M, JXYZ, L, G, m_p, kind)
        l_c, i_p = p[7], p[8]
        x, u, fe = random_state(rng), random_input(rng), rng.uniform(-3, 3, 3)
        out = f(x, u, p, fe)
        F = thrust_force(x, u[0]) + fe
        _, jac, _, jdq = pole_kinematics(x, L)
        kappa = L / (i_p / (m_p * l_c))  # L / L_eff
        A = np.zeros((5, 5))
        rhs_v = np.zeros(5)
        A[:3, :3] = (M + m_p) * np.eye(3)
        A[:3, 3:] = m_p * (l_c / L) * jac
        rhs_v[:3] = F - (M + m_p) * G * E3 - m_p * (l_c / L) * jdq
        A[3:, :3] = kappa * jac.T
        A[3:, 3:] = jac.T @ jac
        rhs_v[3:] = -jac.T @ (jdq + kappa * G * E3)
        sol = np.linalg.solve(A, rhs_v)
        got = out[[1, 3, 5, 13, 15]]
        assert_allclose(got, sol, rtol=1e-11, atol=1e-11 * np.max(np.abs(sol)))


# ---------------------------------------------------------------- 2D thesis model


def test_uniform_rod_plane_matches_thesis_2d_loop_form():
    rng = np.random.default_rng(4)
    for _ in range(50):
        m, l = rng.uniform(0.05, 0.5), L
        p = rp.coupled_params(M, JXYZ, l, G, m, "uniform_rod")
        x = np.zeros(16)
        x[[2, 3, 4, 5]] = rng.uniform(-2, 2, 4)
        x[6] = rng.uniform(-1, 1)  # roll only
        x[9] = rng.uniform(-3, 3)  # wx arbitrary
        x[14] = rng.uniform(-0.6, 0.6) * l
        x[15] = rng.uniform(-1.5, 1.5)
        T = rng.uniform(0, 15)
        fe = np.array([0.0, *rng.uniform(-3, 3, 2)])  # wind in the plane
        out = f(x, np.array([T, 0.0, 0.0, 0.0]), p, fe)
        beta = np.arcsin(x[14] / l)
        dbeta = x[15] / (l * np.cos(beta))
        # thrust direction R e3 with theta = psi = 0: (0, -sin phi, cos phi)
        Fy = -T * np.sin(x[6]) + fe[1]
        Fz = T * np.cos(x[6]) + fe[2]
        sb, cb, h = np.sin(beta), np.cos(beta), 0.5 * m * l
        # thesis loop form, unknowns (y'', z'', beta''):
        #  (M+m) y'' + h cb beta''            = Fy + h dbeta^2 sb
        #  (M+m) z'' - h sb beta''            = Fz + h dbeta^2 cb - (M+m) g
        #  h cb y'' - h sb z'' + m l^2/3 beta'' = h g sb
        A = np.array([[M + m, 0, h * cb], [0, M + m, -h * sb], [h * cb, -h * sb, m * l * l / 3]])
        rv = np.array([Fy + h * dbeta**2 * sb, Fz + h * dbeta**2 * cb - (M + m) * G, h * G * sb])
        yy, zz, bb = np.linalg.solve(A, rv)
        # b = l sin beta  =>  b'' = l cb beta'' - l sb beta'^2
        beta_dd = (out[15] + l * sb * dbeta**2) / (l * cb)
        assert_allclose([out[3], out[5], beta_dd], [yy, zz, bb], rtol=1e-12, atol=1e-12 * np.max(np.abs([yy, zz, bb])))
        assert_allclose(out[[1, 12, 13]], 0.0, atol=1e-15)  # nothing happens along x


# ---------------------------------------------------------------- centre-of-mass law


@pytest.mark.parametrize("kind", ["point_mass", "uniform_rod"])
def test_centre_of_mass_law(kind):
    rng = np.random.default_rng(5)
    for _ in range(50):
        m_p = rng.uniform(0.01, 1.0)
        p = rp.coupled_params(M, JXYZ, L, G, m_p, kind)
        l_c = p[7]
        x, u, fe = random_state(rng), random_input(rng), rng.uniform(-3, 3, 3)
        out = f(x, u, p, fe)
        _, jac, _, jdq = pole_kinematics(x, L)
        rho_dd = jac @ out[[13, 15]] + jdq  # Cartesian rho'' from the outputs
        com_dd = out[[1, 3, 5]] + m_p / (M + m_p) * (l_c / L) * rho_dd
        F = thrust_force(x, u[0]) + fe
        want = F - (M + m_p) * G * E3
        assert_allclose((M + m_p) * com_dd, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))


# ---------------------------------------------------------------- free fall: energy about the CoM


def kinetic_energy_rel(x, p):
    m, length, m_p, l_c, i_p = p[0], p[4], p[6], p[7], p[8]
    _, _, drho, _ = pole_kinematics(x, length)
    v = x[[1, 3, 5]]
    ke = 0.5 * (m + m_p) * v @ v + m_p * (l_c / length) * v @ drho + 0.5 * i_p / length**2 * drho @ drho
    v_com = v + m_p / (m + m_p) * (l_c / length) * drho
    return ke - 0.5 * (m + m_p) * v_com @ v_com


def com_position(x, p):
    m, length, m_p, l_c = p[0], p[4], p[6], p[7]
    rho, _, _, _ = pole_kinematics(x, length)
    return x[[0, 2, 4]] + m_p / (m + m_p) * (l_c / length) * rho


def rk4(x0, u, p, fe, dt, n, impl=rhs_coupled_nb):
    x = x0.copy()
    traj = [x.copy()]
    for _ in range(n):
        k1 = f(x, u, p, fe, impl)
        k2 = f(x + 0.5 * dt * k1, u, p, fe, impl)
        k3 = f(x + 0.5 * dt * k2, u, p, fe, impl)
        k4 = f(x + dt * k3, u, p, fe, impl)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        traj.append(x.copy())
    return np.array(traj)


FREE_FALL_X0 = np.zeros(16)
FREE_FALL_X0[[1, 3, 5]] = [1.0, -0.5, 2.0]
FREE_FALL_X0[[12, 13, 14, 15]] = [0.3, 0.4, -0.2, 0.3]  # tilted and swinging


@pytest.mark.parametrize("kind", ["point_mass", "uniform_rod"])
def test_free_fall_conserves_kinetic_energy_about_com(kind):
    p = rp.coupled_params(M, JXYZ, L, G, 0.3, kind)
    traj = rk4(FREE_FALL_X0, np.zeros(4), p, np.zeros(3), 1e-3, 1000)
    zeta_min = np.min(np.sqrt(L**2 - traj[:, 12] ** 2 - traj[:, 14] ** 2))
    assert zeta_min > 0.3 * L  # stayed well inside the chart
    ke = np.array([kinetic_energy_rel(x, p) for x in traj])
    assert ke[0] > 5e-3  # the relative motion is not trivial
    assert_allclose(ke, ke[0], rtol=1e-8, atol=0)
    # and the CoM falls ballistically
    t = 1.0
    c0 = com_position(traj[0], p)
    v0 = FREE_FALL_X0[[1, 3, 5]] + p[6] / (M + p[6]) * (p[7] / L) * pole_kinematics(traj[0], L)[2]
    assert_allclose(com_position(traj[-1], p), c0 + v0 * t - 0.5 * G * t * t * E3, rtol=0, atol=1e-9)


def test_free_fall_com_check_detects_neglected_reaction():
    """Negative control: with the reaction neglected (m_p = 0 dynamics) the CoM is not ballistic.

    (The energy about the CoM, (I_p/L^2 - m_p^2 c^2/(M+m_p)) |rho'|^2 / 2, cannot tell: in free
    fall G = 0 and both models move the pole along a great circle at constant |rho'|.)
    """
    p = rp.coupled_params(M, JXYZ, L, G, 0.3, "uniform_rod")
    p_massless = p.copy()
    p_massless[6] = 0.0
    traj = rk4(FREE_FALL_X0, np.zeros(4), p_massless, np.zeros(3), 1e-3, 1000)
    c0 = com_position(traj[0], p)
    v0 = FREE_FALL_X0[[1, 3, 5]] + p[6] / (M + p[6]) * (p[7] / L) * pole_kinematics(traj[0], L)[2]
    err = com_position(traj[-1], p) - (c0 + v0 - 0.5 * G * E3)
    assert np.max(np.abs(err)) > 1e-3


def total_energy(x, p, force):
    """KE + gravity potential - F.r for a constant force F on the drone (a conserved quantity)."""
    m, length, m_p, l_c, g = p[0], p[4], p[6], p[7], p[5]
    rho = pole_kinematics(x, length)[0]
    r = x[[0, 2, 4]]
    return total_ke(x, p) + (m + m_p) * g * r[2] + m_p * (l_c / length) * g * rho[2] - force @ r


@pytest.mark.parametrize("kind", ["point_mass", "uniform_rod"])
def test_constant_force_conserves_energy(kind):
    """Fixed attitude (rates 0, torques 0), constant thrust and wind: F is constant, so
    E = KE + V - F.r is conserved; this exercises the coupling factor w (free fall does not)."""
    p = rp.coupled_params(M, JXYZ, L, G, 0.3, kind)
    x0 = FREE_FALL_X0.copy()
    x0[6:9] = [0.2, -0.15, 0.4]
    # a downward push (F_z < 0) makes the upright pole a stable pendulum in the drone's frame
    u = np.array([1.0, 0.0, 0.0, 0.0])
    fe = np.array([1.0, -0.5, -4.0])
    force = thrust_force(x0, u[0]) + fe
    traj = rk4(x0, u, p, fe, 1e-3, 1000)
    assert_array_equal(traj[:, 6:12], np.broadcast_to(x0[6:12], (len(traj), 6)))  # attitude fixed
    assert np.min(np.sqrt(L**2 - traj[:, 12] ** 2 - traj[:, 14] ** 2)) > 0.3 * L
    e = np.array([total_energy(x, p, force) for x in traj])
    ke = np.array([total_ke(x, p) for x in traj])
    assert np.ptp(ke) > 1.0  # energy really is exchanged
    assert_allclose(e, e[0], rtol=0, atol=1e-8 * np.max(np.abs(ke)))
    # negative control: neglecting the reaction breaks it
    p0 = p.copy()
    p0[6] = 0.0
    e_bad = np.array([total_energy(x, p, force) for x in rk4(x0, u, p0, fe, 1e-3, 1000)])
    assert np.ptp(e_bad) > 1e-3


# ---------------------------------------------------------------- linearization at hover


def complex_step_jacobians(x, u, p, fe, step=1e-20):
    z0 = np.concatenate([x, u]).astype(complex)
    jac = np.zeros((16, 20))
    for k in range(20):
        z = z0.copy()
        z[k] += 1j * step
        jac[:, k] = f(z[:16], z[16:], p, fe).imag / step
    return jac[:, :16], jac[:, 16:]


def analytic_hover_linearization(m, m_p, length, g, kind):
    """Hand-derived translational/pole rows at hover, T* = (M + m_p) g.

    Point mass (cart-pendulum, rod compression m_p g at hover, tip force m_p g (a/L)):
        M x'' = T* theta - m_p g a/L,   m_p (x'' + a'') = m_p g a/L
      => a'' = (M + m_p) g/(M L) a - (T*/M) theta,   x'' = (T*/M) theta - m_p g/(M L) a
      (y: theta -> -phi, a -> b), z'' = dT/(M + m_p).
    Uniform rod (thesis 2D loop form linearized, beta = b/L, z'' = 0):
        (M+m) y'' = F_y - m l/2 beta'',   l beta''/3 = g beta/2 - y''/2,  F_y = -T* phi
      => b'' = 6 ((M+m) g b/L - F_y)/(4 M + m),   y'' = (F_y - (m/2) b'')/(M + m).
    Returns the rows of A (16,) and B (4,) for vx, vy, vz, va, vb as dicts.
    """
    T = (m + m_p) * g
    A = {k: np.zeros(16) for k in (1, 3, 5, 13, 15)}
    B = {k: np.zeros(4) for k in (1, 3, 5, 13, 15)}
    if kind == "point_mass":
        A[13][12], A[13][7] = (m + m_p) * g / (m * length), -T / m
        A[15][14], A[15][6] = (m + m_p) * g / (m * length), T / m
        A[1][7], A[1][12] = T / m, -m_p * g / (m * length)
        A[3][6], A[3][14] = -T / m, -m_p * g / (m * length)
    else:
        k = 6.0 / (4 * m + m_p)
        A[13][12], A[13][7] = k * (m + m_p) * g / length, -k * T  # F_x = T* theta
        A[15][14], A[15][6] = k * (m + m_p) * g / length, k * T  # F_y = -T* phi
        A[1][7] = (T - m_p / 2 * (-k * T)) / (m + m_p)
        A[1][12] = -m_p / 2 * A[13][12] / (m + m_p)
        A[3][6] = (-T - m_p / 2 * (k * T)) / (m + m_p)
        A[3][14] = -m_p / 2 * A[15][14] / (m + m_p)
    B[5][0] = 1.0 / (m + m_p)
    return A, B


@pytest.mark.parametrize("kind", ["point_mass", "uniform_rod"])
def test_hover_linearization_matches_analytic(kind):
    m_p = 0.1
    p = rp.coupled_params(M, JXYZ, L, G, m_p, kind)
    x0 = np.zeros(16)
    u0 = np.array([(M + m_p) * G, 0, 0, 0])
    out0 = f(x0, u0, p, np.zeros(3))
    assert_allclose(out0, 0.0, atol=1e-15)  # it is an equilibrium
    A, B = complex_step_jacobians(x0, u0, p, np.zeros(3))
    A_an, B_an = analytic_hover_linearization(M, m_p, L, G, kind)
    for row in (13, 15, 1, 3, 5):
        assert_allclose(A[row], A_an[row], rtol=1e-12, atol=1e-12, err_msg=f"A row {row}")
        assert_allclose(B[row], B_an[row], rtol=1e-12, atol=1e-12, err_msg=f"B row {row}")


def test_hover_linearization_massless_limit():
    p0 = rp.coupled_params(M, JXYZ, L, G, 0.0, "point_mass")
    A0, B0 = complex_step_jacobians(np.zeros(16), np.array([M * G, 0, 0, 0]), p0, np.zeros(3))
    m_p = 1e-9
    p = rp.coupled_params(M, JXYZ, L, G, m_p, "point_mass")
    A, B = complex_step_jacobians(np.zeros(16), np.array([(M + m_p) * G, 0, 0, 0]), p, np.zeros(3))
    assert_allclose(A, A0, rtol=0, atol=1e-6)
    assert_allclose(B, B0, rtol=0, atol=1e-6)
    # and the thesis's A_p: a'' = (g/L) a - g theta
    assert_allclose(A0[13, [12, 7]], [G / L, -G], rtol=1e-14)


def test_massless_limit_away_from_hover():
    """m_p -> 0 is continuous for the point-mass pole on random states (not only at hover)."""
    rng = np.random.default_rng(6)
    p0 = rp.coupled_params(M, JXYZ, L, G, 0.0, "point_mass")
    p = rp.coupled_params(M, JXYZ, L, G, 1e-9, "point_mass")
    for _ in range(20):
        x, u, fe = random_state(rng), random_input(rng), rng.uniform(-3, 3, 3)
        assert_allclose(f(x, u, p, fe), f(x, u, p0, fe), rtol=1e-7, atol=1e-7)


def test_complex_state_python_and_numba_agree():
    rng = np.random.default_rng(7)
    p = rp.coupled_params(M, JXYZ, L, G, 0.2, "uniform_rod")
    x = random_state(rng) + 1j * rng.normal(size=16) * 1e-3
    u, fe = random_input(rng).astype(complex), rng.uniform(-1, 1, 3)
    assert_allclose(f(x, u, p, fe, rp.rhs_coupled), f(x, u, p, fe, rhs_coupled_nb), rtol=1e-13, atol=1e-13)


# ---------------------------------------------------------------- pole_params


def test_pole_params():
    assert rp.pole_params("point_mass", 0.2, 1.5) == pytest.approx((1.5, 0.2 * 1.5**2), rel=1e-15)
    assert rp.pole_params("uniform_rod", 0.2, 1.5) == pytest.approx((0.75, 0.2 * 1.5**2 / 3), rel=1e-15)
    with pytest.raises(ValueError):
        rp.pole_params("cone", 0.2, 1.5)


# ---------------------------------------------------------------- impulses


def momentum(x, p):
    m, length, m_p, l_c = p[0], p[4], p[6], p[7]
    drho = pole_kinematics(x, length)[2]
    return (m + m_p) * x[[1, 3, 5]] + m_p * (l_c / length) * drho


def apply_jump(x, dv):
    y = x.copy()
    y[[1, 3, 5, 13, 15]] += dv
    return y


def point_velocity(x, target, length=L):
    v = x[[1, 3, 5]]
    return v if target == "drone" else v + pole_kinematics(x, length)[2]


def total_ke(x, p):
    m, length, m_p, l_c, i_p = p[0], p[4], p[6], p[7], p[8]
    drho = pole_kinematics(x, length)[2]
    v = x[[1, 3, 5]]
    return 0.5 * (m + m_p) * v @ v + m_p * (l_c / length) * v @ drho + 0.5 * i_p / length**2 * drho @ drho


@pytest.mark.parametrize("kind", ["point_mass", "uniform_rod"])
@pytest.mark.parametrize("target", ["drone", "pole"])
def test_impulse_momentum_and_work(kind, target):
    rng = np.random.default_rng(8)
    for _ in range(30):
        p = rp.coupled_params(M, JXYZ, L, G, rng.uniform(0.01, 1.0), kind)
        x, imp = random_state(rng), rng.uniform(-1, 1, 3)
        dv = rp.impulse_velocity_change(x, p, imp, target)
        y = apply_jump(x, dv)
        assert_allclose(momentum(y, p) - momentum(x, p), imp, rtol=0, atol=1e-13)
        # work of an impulse: dKE = impulse . (v_point^- + v_point^+)/2
        work = imp @ (point_velocity(x, target) + point_velocity(y, target)) / 2
        assert_allclose(total_ke(y, p) - total_ke(x, p), work, rtol=1e-11, atol=1e-13)


def test_drone_impulse_matches_short_force_pulse():
    """impulse_velocity_change vs integrating rhs_coupled with f_ext = impulse/tau (g = T = 0)."""
    rng = np.random.default_rng(9)
    p = rp.coupled_params(M, JXYZ, L, 0.0, 0.3, "uniform_rod")
    x, imp = random_state(rng), np.array([0.4, -0.3, 0.5])
    x[6:12] = 0.0
    tau = 1e-6
    traj = rk4(x, np.zeros(4), p, imp / tau, tau / 20, 20)
    dv_sim = (traj[-1] - x)[[1, 3, 5, 13, 15]]
    assert_allclose(dv_sim, rp.impulse_velocity_change(x, p, imp, "drone"), rtol=0, atol=1e-5)


def test_impulse_massless_pole():
    rng = np.random.default_rng(10)
    p0 = rp.coupled_params(M, JXYZ, L, G, 0.0, "point_mass")
    p_small = rp.coupled_params(M, JXYZ, L, G, 1e-9, "point_mass")
    for _ in range(20):
        x, imp = random_state(rng), rng.uniform(-1, 1, 3)
        dv = rp.impulse_velocity_change(x, p0, imp, "drone")
        assert_allclose(dv[:3], imp / M, rtol=1e-15, atol=0)
        # tip velocity perpendicular to the rod unchanged
        _, jac, _, _ = pole_kinematics(x, L)
        assert_allclose(jac.T @ (dv[:3] + jac @ dv[3:]), 0.0, atol=1e-14)
        # continuous limit of the massive point-mass pole
        assert_allclose(dv, rp.impulse_velocity_change(x, p_small, imp, "drone"), rtol=0, atol=1e-8)
    upright = np.zeros(16)
    dv = rp.impulse_velocity_change(upright, p0, [0.2, -0.1, 0.3], "drone")
    assert_allclose(dv[3:], -dv[:2], rtol=1e-15, atol=0)
    with pytest.raises(ValueError):
        rp.impulse_velocity_change(upright, p0, [0.2, 0, 0], "pole")
    with pytest.raises(ValueError):
        rp.impulse_velocity_change(upright, p_small, [0.2, 0, 0], "tip")


def test_plant_with_zero_pole_mass_is_the_thesis_model_bit_for_bit():
    rng = np.random.default_rng(11)
    plant = PlantParams(mass=M, inertia=JXYZ, pole_length=L, gravity=G)
    for _ in range(20):
        x, u = random_state(rng), random_input(rng)
        want = np.zeros(16)
        frozen_rhs(x, u, np.array([M, *JXYZ, L, G]), want)
        assert_array_equal(dynamics(x, u, plant), want)
    assert_array_equal(plant_vector(plant)[6:], [0.0, L, 0.0])


def test_lanes_are_independent_and_equal_one_lane_each_bit_for_bit():
    """A batch mixing massless and massive poles: every lane of the compiled lane code equals the
    compiled one-lane evaluation of its column exactly, and the Python one to rounding (numpy's
    sines and cosines against the kernel's, within 1 ulp); lanes outside b0..b1 are not touched."""
    rng = np.random.default_rng(7)
    nb = 9
    params = [rp.coupled_params(M * (1 + 0.1 * b), JXYZ, L, G, (0.0, 0.05, 0.7)[b % 3],
                                ("point_mass", "uniform_rod")[b % 2]) for b in range(nb)]
    P = np.array(params).T.copy()
    X = np.array([random_state(rng) for _ in range(nb)]).T.copy()
    Uin = np.array([random_input(rng) for _ in range(nb)]).T.copy()
    F = rng.uniform(-1, 1, (3, nb))
    out = np.full((16, nb), np.nan)
    rhs_lanes_nb(X, Uin, P, F, out, np.empty((rp.N_TRIG, nb)), np.uint64(1), np.uint64(nb - 1))
    assert np.isnan(out[:, 0]).all() and np.isnan(out[:, -1]).all()
    for b in range(1, nb - 1):
        assert_array_equal(out[:, b], f(X[:, b], Uin[:, b], P[:, b], F[:, b], rhs_coupled_nb), err_msg=f"lane {b}")
        assert_allclose(out[:, b], f(X[:, b], Uin[:, b], P[:, b], F[:, b], rp.rhs_coupled), rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("kind", ["point_mass", "uniform_rod"])
@pytest.mark.parametrize("target", ["drone", "pole"])
def test_kernel_impulse_jump_equals_the_linear_algebra(kind, target):
    jump = _impulse_jump
    rng = np.random.default_rng(12)
    for m_p in (0.0, 0.05, 0.7):
        if m_p == 0.0 and target == "pole":
            continue
        p = rp.coupled_params(M, JXYZ, L, G, m_p, kind)
        for _ in range(10):
            x, imp = random_state(rng), rng.uniform(-1, 1, 3)
            out = np.zeros(5)
            jump(x, p, imp, target == "pole", out, np.full((5, 6), np.nan))
            assert_allclose(out, rp.impulse_velocity_change(x, p, imp, target), rtol=1e-12, atol=1e-13)
