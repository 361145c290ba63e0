"""Margins of a design: closed-form cases, the two delay methods, the thesis design."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import CONFIGS
from poledrone.config.loader import load_config
from poledrone.control import disk, loop, margins
from poledrone.control.design import design

M = SimpleNamespace(**{k: getattr(mod, k) for mod in (loop, disk, margins) for k in dir(mod) if not k.startswith("__")})

def static(A, B, K):
    """A plant with the static controller du = -K e (no controller states)."""
    A, B, K = np.atleast_2d(A).astype(float), np.atleast_2d(B).astype(float), np.atleast_2d(K).astype(float)
    n, m = B.shape
    return A, B, np.zeros((0, 0)), np.zeros((0, n)), np.zeros((m, 0)), -K


def test_scan_bisect_finds_first_loss():
    br = M.scan_bisect(lambda p: p < 0.3 or 0.5 < p < 0.6, np.linspace(0, 1, 11), tol=1e-9)
    assert_allclose([br.stable, br.unstable], 0.3, rtol=1e-8)
    br = M.scan_bisect(lambda k: k < 37, [0, 1, 2, 4, 8, 16, 32, 64], tol=0, integer=True)
    assert (br.stable, br.unstable) == (36, 37)
    assert M.scan_bisect(lambda p: True, [1, 2, 3], tol=1e-6).unstable == math.inf


@pytest.mark.parametrize("a, b, k", [(0.0, 1.0, 2.0), (1.0, 2.0, 1.5), (-1.0, 1.0, 3.0)])
def test_scalar_delay_margin_closed_form(a, b, k):
    # x' = a x + b u, u = -k x(t - tau), kb > |a|: s - a + kb e^{-s tau} = 0 on s = j w gives
    # w = sqrt((kb)^2 - a^2), e^{-j w tau} = (a - j w) / kb  ->  tau = atan2(w, a) / w.
    w = math.sqrt((k * b) ** 2 - a ** 2)
    tau = math.atan2(w, a) / w
    dm = M.delay_margin(*static(a, b, k), tol=1e-9)
    assert_allclose(dm.tau, tau, rtol=1e-7)
    assert_allclose(dm.omega, w, rtol=1e-6)
    # the sampled cross-check: exact tau inside its bracket, widened by one step h
    assert dm.tau_discrete[0] - dm.step <= dm.tau <= dm.tau_discrete[1] + dm.step
    assert_allclose(dm.agreement, 0, atol=dm.step)


def test_lag_margin_routh_hurwitz():
    # x'' = u_act, u_cmd = -kp x - kd x', T u_act' = u_cmd - u_act:
    # T s^3 + s^2 + kd s + kp Hurwitz iff kd > T kp  ->  T_max = kd / kp.
    kp, kd = 4.0, 0.8
    lm = M.motor_lag_margin(*static([[0, 1], [0, 0]], [[0], [1]], [[kp, kd]]), tol=1e-9)
    assert_allclose(lm.tau_m, kd / kp, rtol=1e-8)
    assert lm.bracket[0] < kd / kp <= lm.bracket[1]


@pytest.mark.parametrize("f, g_max", [(0.0, 2.0), (0.25, 4.0), (0.5, 2.0), (1.0, 1.0)])
def test_sample_time_integrator(f, g_max):
    # x' = u, u held = -k x_k (after a delay f Ts):
    # x_{k+1} = x_k - g (f x_{k-1} + (1 - f) x_k), g = k Ts; Jury: g f < 1 and g (1 - 2 f) < 2.
    # f = 0: k Ts < 2;  f = 1 (one whole sample): k Ts < 1.
    k = 5.0
    st = M.max_sample_time(*static(0.0, 1.0, k), tol=1e-9, delay_samples=f)
    assert_allclose(st.Ts, g_max / k, rtol=1e-8)


def test_sample_time_with_dynamic_controller_matches_continuous_limit():
    # a small Ts must be stable and reproduce the continuous closed loop's poles
    A, B = np.array([[0.0]]), np.array([[1.0]])
    Ac, Bc, Cc, Dc = np.array([[-2.0]]), np.array([[2.0]]), np.array([[-1.0]]), np.array([[-0.5]])
    Ts = 1e-4
    Mz = M.sampled_loop(A, B, Ac, Bc, Cc, Dc, Ts=Ts)
    A_ol, B_ol, C_ol = M.open_loop(A, B, Ac, Bc, Cc, Dc)
    s = np.sort_complex(np.log(np.linalg.eigvals(Mz)) / Ts)
    assert_allclose(s, np.sort_complex(np.linalg.eigvals(A_ol + B_ol @ C_ol)), rtol=1e-3)


def test_disk_margin_scalar_integrator():
    # L = k / s (negative feedback): S - T = (s - k) / (s + k), |S - T| = 1 -> alpha = 2,
    # gain range (0, inf), phase 90 deg.
    dm = M.disk_margins(*static(0.0, 1.0, 3.0), omega=np.logspace(-2, 3, 200))
    assert_allclose(dm.all_loops.alpha, 2.0, rtol=1e-6)
    assert_allclose(dm.per_loop[0].phase_deg, 90.0, atol=1e-3)


def test_disk_margin_first_order_closed_form():
    # L = k / (s + p), negative feedback: S - T = (1 - L) / (1 + L) = (j w + p - k) / (j w + p + k),
    # whose modulus grows with w towards 1 (any strictly proper L: alpha <= 2), so on a grid
    # ending at w_end, alpha = 2 |j w_end + p + k| / |j w_end + p - k|.
    k, p = 3.0, 1.0
    omega = np.logspace(-4, 2, 400)
    w = omega[-1]
    expected = 2 * abs(1j * w + p + k) / abs(1j * w + p - k)
    dm = M.disk_margins(*static(-p, 1.0, k), omega=omega)
    assert_allclose(dm.all_loops.alpha, expected, rtol=1e-9)
    assert_allclose(dm.per_loop[0].alpha, expected, rtol=1e-9)
    assert_allclose(dm.all_loops.omega, w, rtol=1e-12)


def test_disk_margin_gain_range_formula():
    # balanced disk of size alpha: gains (2 - a)/(2 + a) .. (2 + a)/(2 - a), phase 2 atan(a/2)
    (lo, hi), db, pm = M._disk_from_alpha(0.5)
    assert_allclose([lo, hi, pm], [0.6, 1 / 0.6, math.degrees(2 * math.atan(0.25))], rtol=1e-12)
    assert_allclose(db, 20 * math.log10(1 / 0.6), rtol=1e-12)


# --------------------------------------------------------------------------- thesis design
@pytest.fixture(scope="module")
def thesis():
    config = load_config(CONFIGS / "circle.yaml")
    d = design(config)
    loop = (d.linear.A, d.linear.B, *d.controller_ss())
    m = margins.margins_of_design(d, design_plant=config.model_plant.params(), plant=config.plant.params())
    return loop, m


def test_thesis_delay_methods_agree(thesis):
    _, m = thesis
    d = m.delay
    # sampled loop with k-step delay and hold ~ continuous delay (k + 1/2) h: O(h) agreement
    assert_allclose(d.tau, 0.5 * (d.tau_discrete[0] + d.tau_discrete[1]), atol=d.step)
    assert d.tau_discrete[0] - d.step <= d.tau <= d.tau_discrete[1] + d.step
    assert d.tol <= 1e-6 * d.tau * 1.0001


def test_thesis_delay_margin_is_tight(thesis):
    # just inside / outside the exact margin, with a finer independent discretization
    loop, m = thesis
    A_ol, B_ol, C_ol = M.open_loop(*loop)
    # k held steps act like a delay of about (k + 1/2) h: 96.5 h = 0.965 tau, 103.5 h = 1.035 tau
    h = m.delay.tau / 100
    assert M.discrete_delay_stable(A_ol, B_ol, C_ol, step=h, k=96)
    assert not M.discrete_delay_stable(A_ol, B_ol, C_ol, step=h, k=103)


def test_thesis_margins_positive_and_finite(thesis):
    _, m = thesis
    values = {
        "delay tau (s)": m.delay.tau,
        "motor lag tau_m (s)": m.motor_lag.tau_m,
        "max Ts (s)": m.sample_time.Ts,
        "max Ts, 1-sample delay (s)": m.sample_time_one_delay.Ts,
        "disk alpha, all loops": m.disk.all_loops.alpha,
        "disk phase, all loops (deg)": m.disk.all_loops.phase_deg,
        "mass m_lo (kg)": m.mass.m_lo,
        "mass m_hi (kg)": m.mass.m_hi,
    }
    for name, v in values.items():
        print(f"{name}: {v:.6g}")
    for pl in m.disk.per_loop:
        print(f"disk loop {pl.loop}: alpha {pl.alpha:.4f}, gain {pl.gain_range[0]:.4f}..{pl.gain_range[1]:.4f}, "
              f"phase {pl.phase_deg:.2f} deg at {pl.omega:.1f} rad/s")
    print("runtime (s):", {k: round(v, 3) for k, v in m.runtime.items()})
    assert all(math.isfinite(v) and v > 0 for v in values.values())
    assert m.sample_time_one_delay.Ts < m.sample_time.Ts  # a computation delay costs margin
    assert m.disk.all_loops.alpha <= min(pl.alpha for pl in m.disk.per_loop) * (1 + 1e-9)
    assert m.mass.m_lo < m.mass.design_mass < m.mass.m_hi


def test_thesis_mass_range_contains_thrust_disk_gains(thesis):
    # the mass only scales the thrust column of B by m_design / m: a pure thrust-loop gain, so
    # the thrust loop's disk gain range (gain and phase together, conservative) must lie inside
    _, m = thesis
    lo, hi = m.disk.per_loop[0].gain_range
    assert m.mass.design_mass / m.mass.m_hi < lo
    if m.mass.lo_found:
        assert hi < m.mass.design_mass / m.mass.m_lo


def test_to_dict_is_json(thesis):
    import json

    _, m = thesis
    data = json.loads(json.dumps(m.to_dict(), allow_nan=False))
    assert data["delay"]["tau"] == pytest.approx(m.delay.tau)
    assert "method" in data["sample_time"] and "tol" in data["motor_lag"]


def test_thesis_delay_with_step_independent_of_tau(thesis):
    # h fixed a priori (40 us), not derived from the exact tau: still agrees within ~h
    loop, m = thesis
    d = M.delay_margin(*loop, step=4e-5)
    assert_allclose(d.tau, m.delay.tau, rtol=1e-12)
    assert d.tau_discrete[0] <= d.tau <= d.tau_discrete[1] + d.step
    assert_allclose(d.agreement, 0, atol=d.step)


def test_thesis_margins_reference_values(thesis):
    # measured once with this module (exact method); they move only if the design does
    _, m = thesis
    assert_allclose(m.delay.tau, 1.6602e-3, rtol=1e-3)
    assert_allclose(m.delay.omega, 861.5, rtol=1e-3)
    assert_allclose(m.motor_lag.tau_m, 44.29e-3, rtol=1e-3)
    assert_allclose(m.sample_time.Ts, 3.204e-3, rtol=1e-3)
    assert_allclose(m.disk.all_loops.alpha, 1.274, rtol=1e-3)


def test_sweep_margins_match_the_full_computation(thesis):
    _, m = thesis
    cells = margins.sweep_margins(design(load_config(CONFIGS / "circle.yaml")))
    assert set(cells) == set(margins.SWEEP_MARGINS)
    assert_allclose(cells["delay_margin_s"], m.delay.tau, rtol=1e-4)
    assert_allclose(cells["motor_lag_margin_s"], m.motor_lag.tau_m, rtol=1e-3)


def test_sweep_with_margins_columns(tmp_path):
    from typer.testing import CliRunner

    from poledrone.cli import app
    from poledrone.results.table import read_rows

    out = tmp_path / "s"
    result = CliRunner().invoke(app, ["sweep", str(CONFIGS / "circle.yaml"), "--grid",
                                      "controller.state_weights.wx=5,50", "--margins", "--rank-by", "delay_margin_s",
                                      "--set", "simulation.duration=0.1", "--out", str(out), "--workers", "1"])
    assert result.exit_code == 0, result.output
    header, rows = read_rows(out / "metrics.csv")
    assert header[-4:] == ("delay_margin_s", "motor_lag_margin_s", "status", "error")
    by_gain = {r["controller.state_weights.wx"]: float(r["delay_margin_s"]) for r in rows}
    expected = margins.sweep_margins(design(load_config(CONFIGS / "circle.yaml",
                                                        overrides=["controller.state_weights.wx=5"])))
    assert_allclose(by_gain["5"], expected["delay_margin_s"], rtol=1e-12)
    assert_allclose(by_gain["50"], 1.6602e-3, rtol=1e-3)  # the thesis weight
