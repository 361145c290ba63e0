"""Controller and observer synthesis (poledrone.control.design) and the FS-LQR filters (poledrone.control.shaping)."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg as sla
from numpy.testing import assert_allclose
from scipy.optimize import linear_sum_assignment

from poledrone.config.schema import (
    INPUT_NAMES,
    STATE_NAMES,
    IntegratorWeight,
    LeadWeight,
    PlantConfig,
    ResonatorIntegratorWeight,
    ResonatorWeight,
    TfWeight,
)
from poledrone.control.design import (
    DesignError,
    analyse_plant,
    augment,
    check_lqr_assumptions,
    design,
    design_observer,
    lqr_gain,
    match_poles,
    solve_lqr,
    sort_slowest_first,
)
from poledrone.config.loader import config_from_dict
from poledrone.model.plant import linearize
from poledrone.control.placement import place
from poledrone.control.shaping import tf2ss, weight_filter

OMEGAS = np.array([0.1, 1.0, 2.5, 7.0, 40.0, 666.0, 5000.0])


# --------------------------------------------------------------------------- helpers
def assert_same_spectrum(p, q, *, rtol):
    """Equal multisets of eigenvalues (optimal matching, relative to the largest magnitude)."""
    p, q = np.asarray(p, complex), np.asarray(q, complex)
    assert p.shape == q.shape
    cost = np.abs(p[:, None] - q[None, :])
    rows, cols = linear_sum_assignment(cost)
    scale = np.maximum(np.abs(p[rows]), 1.0)
    assert np.all(cost[rows, cols] <= rtol * scale), np.max(cost[rows, cols] / scale)


def cfg(controller=None, **extra):
    data = dict(extra)
    if controller is not None:
        data["controller"] = controller
    return config_from_dict(data)


def freq_resp(A, B, C, D, w):
    n = A.shape[0]
    return C @ np.linalg.solve(1j * w * np.eye(n) - A, B) + D if n else D.astype(complex)


@pytest.fixture(scope="module")
def fslqr():
    return design(cfg())


@pytest.fixture(scope="module")
def plain_lqr():
    return design(cfg({"kind": "lqr"}))


# --------------------------------------------------------------------------- solve_lqr known answers
@pytest.mark.parametrize("q, r", [(4.0, 0.25), (1.0, 1.0), (50.0, 2.0)])
def test_scalar_lqr(q, r):
    K = solve_lqr(np.zeros((1, 1)), np.ones((1, 1)), np.array([[q]]), np.array([[r]]), np.zeros((1, 1)),
                  names=("s",))
    assert K.shape == (1, 1)
    assert_allclose(K[0, 0], np.sqrt(q / r), rtol=1e-10)


def test_double_integrator_lqr():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K = solve_lqr(A, B, np.eye(2), np.eye(1), np.zeros((2, 1)), names=("p", "v"))
    assert_allclose(K, [[1.0, np.sqrt(3.0)]], rtol=1e-10)


def test_scalar_cross_term_lqr():
    """A = a, B = 1: P solves 2 a P - (P + N)^2 / R + Q = 0, K = (P + N) / R."""
    a, q, r, nn = 0.5, 3.0, 2.0, 1.0
    K = solve_lqr(np.array([[a]]), np.ones((1, 1)), np.array([[q]]), np.array([[r]]), np.array([[nn]]),
                  names=("s",))
    # (P + N) = r (a + sqrt(a^2 + (q - nn^2/r)/r + 2 a nn / r))  from the quadratic in k = (P + N)/r
    # with P = r k - nn: 2 a (r k - nn) - r k^2 + q = 0  ->  r k^2 - 2 a r k + 2 a nn - q = 0
    k = (2 * a * r + np.sqrt((2 * a * r) ** 2 - 4 * r * (2 * a * nn - q))) / (2 * r)
    assert_allclose(K[0, 0], k, rtol=1e-10)
    assert a - K[0, 0] < 0


# --------------------------------------------------------------------------- default FS-LQR
def test_a_shared_plant_analysis_gives_the_same_design(fslqr):
    """design(plant=analyse_plant(...)) is design() exactly; another plant's analysis is refused."""
    config = cfg()
    shared = design(config, plant=analyse_plant(config.model_plant.params()))
    for name in ("A_a", "B_a", "Q_a", "R_a", "N_a", "K", "closed_loop_poles"):
        np.testing.assert_array_equal(getattr(shared, name), getattr(fslqr, name), err_msg=name)
    assert shared.controllability_plant == fslqr.controllability_plant
    given = analyse_plant(config.model_plant.params())
    assert design(config, plant=given).linear is given.linear  # the given analysis is used, not recomputed
    assert not given.linear.A.flags.writeable  # shared by the designs on that plant: read-only
    other = analyse_plant(cfg(plant={"mass": 0.6}).model_plant.params())
    with pytest.raises(ValueError, match="another plant"):
        design(config, plant=other)


def test_fslqr_shapes_and_names(fslqr):
    assert fslqr.kind == "fslqr"
    assert fslqr.K.shape == (4, 25)
    assert fslqr.A_a.shape == (25, 25) and fslqr.B_a.shape == (25, 4)
    assert fslqr.Q_a.shape == (25, 25) and fslqr.R_a.shape == (4, 4) and fslqr.N_a.shape == (25, 4)
    names = fslqr.augmented_states
    assert len(names) == 25 and len(set(names)) == 25
    assert names[:16] == STATE_NAMES
    assert len(fslqr.controller_states) == 9
    assert fslqr.controller_states == names[16:]


def test_fslqr_matches_python_control_and_scipy(fslqr):
    d = fslqr
    K_ctrl, _, _ = control.lqr(d.A_a, d.B_a, d.Q_a, d.R_a, d.N_a)
    assert_allclose(d.K, np.asarray(K_ctrl), rtol=1e-6, atol=1e-9 * np.abs(d.K).max())
    P = sla.solve_continuous_are(d.A_a, d.B_a, d.Q_a, d.R_a, s=d.N_a)
    K_sp = np.linalg.solve(d.R_a, d.B_a.T @ P + d.N_a.T)
    assert_allclose(d.K, K_sp, rtol=1e-6, atol=1e-9 * np.abs(d.K).max())


def test_fslqr_closed_loop(fslqr):
    d = fslqr
    poles = d.closed_loop_poles
    assert poles.shape == (25,)
    assert np.all(poles.real < 0)
    assert_same_spectrum(poles, np.linalg.eigvals(d.A_a - d.B_a @ d.K), rtol=1e-9)
    assert np.all(np.diff(poles.real) <= 1e-9 * np.abs(poles).max())  # slowest first
    # SPEC §5: fastest pole near 600 rad/s, far below the plain LQR's
    assert 300 < np.abs(poles.real).max() < 1500


def test_fslqr_cost_structure(fslqr):
    d = fslqr
    assert_allclose(d.Q_a, d.Q_a.T, rtol=0, atol=1e-12)
    assert np.linalg.eigvalsh(d.Q_a).min() > -1e-9 * np.abs(d.Q_a).max()
    # lead (0.03 s + 1)/(0.0015 s + 1) has high-frequency gain 20: R_a = 400 I
    assert_allclose(d.R_a, 400.0 * np.eye(4), rtol=1e-12)
    # constant state weights enter Q_a squared on the plant block
    i = STATE_NAMES.index("roll")
    assert_allclose(d.Q_a[i, i], 70.0**2, rtol=1e-12)
    assert_allclose(d.Q_a[STATE_NAMES.index("x"), STATE_NAMES.index("x")], 0.0, atol=1e-12)


def test_controller_ss_closes_the_same_loop(fslqr):
    d = fslqr
    Ac, Bc, Cc, Dc = d.controller_ss()
    assert Ac.shape == (9, 9) and Bc.shape == (9, 16) and Cc.shape == (4, 9) and Dc.shape == (4, 16)
    A, B = d.linear.A, d.linear.B
    A_cl = np.block([[A + B @ Dc, B @ Cc], [Bc, Ac]])
    assert_same_spectrum(np.linalg.eigvals(A_cl), d.closed_loop_poles, rtol=1e-8)



def test_controller_parts_fold_into_controller_ss(fslqr, plain_lqr):
    """The input filters driven by du (controller_parts) are the folded controller (controller_ss):
    Ac = Af + Ef Cc, Bc = Bf + Ef Dc; the state filters' rows do not read du, the filters' own
    blocks are the filter bank's."""
    Ac, Bc, Cc, Dc = fslqr.controller_ss()
    Af, Bf, Ef, Cc2, Dc2 = fslqr.controller_parts()
    nq = fslqr.bank.A_q.shape[0]
    assert Ef.shape == (9, 4) and not Ef[:nq].any() and not Bf[nq:].any()
    assert_allclose(Af + Ef @ Cc2, Ac, rtol=1e-13, atol=1e-13 * np.abs(Ac).max())
    assert_allclose(Bf + Ef @ Dc2, Bc, rtol=1e-13, atol=1e-13 * np.abs(Bc).max())
    assert_allclose(Af[nq:, nq:], fslqr.bank.A_r, rtol=0, atol=0)
    assert_allclose(Ef[nq:], fslqr.bank.B_r, rtol=0, atol=0)
    assert_allclose(Cc2, Cc, rtol=0, atol=0)
    assert_allclose(Dc2, Dc, rtol=0, atol=0)
    Af, Bf, Ef, Cc, Dc = plain_lqr.controller_parts()
    assert Af.shape == (0, 0) and Bf.shape == (0, 16) and Ef.shape == (0, 4) and Cc.shape == (4, 0)
    assert_allclose(Dc, -plain_lqr.K, rtol=0, atol=0)

def test_sort_slowest_first():
    p = np.array([-10.0, -0.5 + 2j, -3.0, -0.5 - 2j, -100 + 1j])
    s = sort_slowest_first(p)
    assert_allclose(s, [-0.5 - 2j, -0.5 + 2j, -3.0, -10.0, -100 + 1j], rtol=0, atol=0)


# --------------------------------------------------------------------------- plain LQR
def test_plain_lqr(plain_lqr):
    d = plain_lqr
    assert d.kind == "lqr"
    assert d.K.shape == (4, 16)
    assert d.augmented_states == STATE_NAMES
    assert d.bank is None
    assert np.all(d.closed_loop_poles.real < 0)
    assert_same_spectrum(d.closed_loop_poles, np.linalg.eigvals(d.A_a - d.B_a @ d.K), rtol=1e-9)
    Q = np.diag([400.0, 400, 400, 400, 400, 400, 4900, 4900, 4900, 2500, 2500, 2500, 4900, 4900, 4900, 4900])
    assert_allclose(d.Q_a, Q, rtol=0, atol=0)
    assert_allclose(d.R_a, 2 * np.eye(4), rtol=0, atol=0)
    P = sla.solve_continuous_are(d.A_a, d.B_a, d.Q_a, d.R_a)
    assert_allclose(d.K, np.linalg.solve(d.R_a, d.B_a.T @ P), rtol=1e-6, atol=1e-9 * np.abs(d.K).max())
    # plain LQR with R = 2 I is much faster than the FS-LQR (SPEC §5)
    assert np.abs(d.closed_loop_poles.real).max() > 3000
    Ac, Bc, Cc, Dc = d.controller_ss()
    assert Ac.shape == (0, 0)
    assert_allclose(Dc, -d.K, rtol=0, atol=0)


def test_design_uses_design_plant():
    d = design(cfg(plant={"mass": 0.5}, design_plant={"mass": 0.8}))
    assert_allclose(d.linear.B[5, 0], 1 / 0.8, rtol=1e-12)


# --------------------------------------------------------------------------- assumption failures
def test_zero_input_weight_is_rejected():
    with pytest.raises(DesignError, match=r"R_a is not positive definite.*thrust"):
        design(cfg({"input_weights": {"thrust": 0.0}}))


def test_lead_without_direct_feedthrough_is_rejected():
    with pytest.raises(DesignError, match=r"R_a is not positive definite.*tau_y"):
        design(cfg({"input_weights": {"tau_y": {"lead": {"zero_tau": 0.0, "pole_tau": 0.01}}}}))


def test_zero_position_weights_not_detectable():
    with pytest.raises(DesignError, match=r"not detectable") as info:
        design(cfg({"state_weights": {"x": 0.0, "y": 0.0}}))
    assert "x" in str(info.value).split("give a nonzero weight to", 1)[1]


def test_zero_position_weights_hint_names_both_and_lists_the_mode_once():
    with pytest.raises(DesignError) as info:
        design(cfg({"state_weights": {"x": 0.0, "y": 0.0}}))
    message = str(info.value)
    hint = message.split("give a nonzero weight to", 1)[1].strip(" )")
    assert {s.strip() for s in hint.split(",")} == {"x", "y"}
    modes = message.split("mode(s)", 1)[1].split("carry", 1)[0]
    assert [m.strip() for m in modes.split(",")] == ["0"]


def test_plain_lqr_zero_q_not_detectable():
    with pytest.raises(DesignError, match=r"not detectable.*yaw"):
        design(cfg({"kind": "lqr", "q": {"yaw": 0.0, "wz": 0.0}}))


def test_indefinite_Q_is_rejected():
    with pytest.raises(DesignError, match=r"indefinite"):
        check_lqr_assumptions(np.zeros((2, 2)), np.eye(2), np.diag([1.0, -1.0]), np.eye(2), np.zeros((2, 2)),
                              names=("s1", "s2"))
    # a cross term too large for Q: Q - N R^-1 N^T indefinite although Q is positive definite
    with pytest.raises(DesignError, match=r"indefinite"):
        check_lqr_assumptions(-np.eye(1), np.eye(1), np.eye(1), np.eye(1), 2.0 * np.eye(1), names=("s",))


def test_a_cross_term_cancelling_a_large_Q_is_not_called_indefinite():
    # a tf input weight of gain 1e4 realizes C_r ~ 1e8: Q_a and N_a R_a^-1 N_a^T are ~1e16 in the
    # input filters' block, where Q_bar is exactly zero; its rounding (eigenvalue -2 here) is not
    # indefiniteness, and the design solves (the gain equal to scipy's)
    g = 1e4
    d = design(cfg({"input_weights": {k: {"tf": {"num": [0.03 * g, g], "den": [0.0015, 1.0]}}
                                      for k in ("thrust", "tau_x", "tau_y", "tau_z")}}))
    NRN = d.N_a @ np.linalg.solve(d.R_a, d.N_a.T)
    assert np.abs(NRN).max() > 1e15 and np.linalg.eigvalsh(d.Q_a - NRN).min() < -1.0  # the case: rounding of -1 or less
    P = sla.solve_continuous_are(d.A_a, d.B_a, d.Q_a, d.R_a, s=d.N_a)
    assert_allclose(d.K, np.linalg.solve(d.R_a, d.B_a.T @ P + d.N_a.T), rtol=0, atol=1e-10 * np.abs(d.K).max())


def test_a_mode_the_weights_barely_move_is_refused_with_the_reason():
    # a 30 rad/s resonator at gain 1 leaves its own mode at -1.2e-7 +- 30j: inside the check's margin
    # (1e-9 of the fastest mode, 7.2e-7), where rounding of a mode the cost does not see lands too
    weights = {a: {"resonator": {"gain": 1.0, "omega": 30.0}} for a in "xy"}
    with pytest.raises(DesignError, match=r"not stable to working accuracy: its slowest mode -1\.2\de-07 ± 30j "
                                          r"lies within 7\.\de-07 .*raise it") as info:
        design(cfg({"state_weights": weights}))
    assert "\n" not in str(info.value)
    weights = {a: {"resonator": {"gain": 10.0, "omega": 30.0}} for a in "xy"}
    assert design(cfg({"state_weights": weights})).closed_loop_poles[0].real < -1e-6


def test_non_positive_R_is_rejected_directly():
    with pytest.raises(DesignError, match=r"R_a is not positive definite"):
        check_lqr_assumptions(-np.eye(2), np.eye(2), np.eye(2), np.diag([1.0, 0.0]), np.zeros((2, 2)),
                              names=("s1", "s2"))


def test_not_stabilizable_is_rejected():
    A = np.diag([1.0, -1.0])
    B = np.array([[0.0], [1.0]])
    with pytest.raises(DesignError, match=r"not stabilizable"):
        check_lqr_assumptions(A, B, np.eye(2), np.eye(1), np.zeros((2, 1)), names=("s1", "s2"))
    with pytest.raises(DesignError, match=r"not stabilizable"):
        solve_lqr(A, B, np.eye(2), np.eye(1), np.zeros((2, 1)), names=("s1", "s2"))


def test_valid_assumptions_pass():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    assert check_lqr_assumptions(A, B, np.eye(2), np.eye(1), np.zeros((2, 1)), names=("p", "v")) is None


def _rotated_chain_problem(seed=1):
    n = 4
    A = np.diag(np.ones(n - 1), 1)  # integrator chain p' = v, ... , u at the end
    B = np.zeros((n, 1))
    B[-1] = 1.0
    Q = np.diag([0.0, 1.0, 1.0, 1.0])  # the chain's position carries no cost: not detectable
    T = np.linalg.qr(np.random.default_rng(seed).normal(size=(n, n)))[0]
    return T @ A @ T.T, T @ B, T @ Q @ T.T, np.eye(1), np.zeros((n, 1))


def test_undetectable_chain_in_rotated_basis_is_rejected():
    A, B, Q, R, N = _rotated_chain_problem()
    with pytest.raises(DesignError, match=r"not detectable|not stable"):
        solve_lqr(A, B, Q, R, N, names=("s1", "s2", "s3", "s4"))


def test_undetectable_chain_in_natural_basis_is_rejected():
    n = 4
    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros((n, 1))
    B[-1] = 1.0
    with pytest.raises(DesignError, match=r"not detectable.*p"):
        solve_lqr(A, B, np.diag([0.0, 1.0, 1.0, 1.0]), np.eye(1), np.zeros((n, 1)), names=("p", "v", "acc", "jerk"))


# --------------------------------------------------------------------------- observer
@pytest.mark.parametrize("poles", [(-1.0, -2.0, -5.0, -12.0), (-10.0, -20.0, -50.0, -120.0),
                                   (-2 + 1j, -2 - 1j, -3.0, -4.0), (-3 + 2j, -3 - 2j, -6 + 1j, -6 - 1j)])
def test_observer_places_poles(poles):
    plant = PlantConfig(pole_length=0.8).params()
    lin = linearize(plant)
    obs = design_observer(lin, poles)
    assert obs.H.shape == (4, 2)
    assert np.isrealobj(obs.H)
    assert_same_spectrum(np.linalg.eigvals(obs.A_p + obs.H @ obs.C_p), poles, rtol=1e-8)
    assert_allclose(obs.achieved_poles, np.array(poles, complex), rtol=1e-8, atol=1e-10)
    assert_allclose(obs.requested_poles, np.array(poles, complex), rtol=0, atol=0)
    assert obs.observability.full
    g = plant.gravity
    assert_allclose(obs.A_p[1, 0], g / 0.8, rtol=1e-12)


def test_design_with_observer_config():
    d = design(cfg({"feedback": "observer"}, observer={"poles": [[-2, 1], [-2, -1], -5, -12]}))
    assert d.observer is not None
    assert_allclose(d.observer.achieved_poles, [-2 + 1j, -2 - 1j, -5, -12], rtol=1e-8)
    assert design(cfg()).observer is None


# --------------------------------------------------------------------------- shaping filters
def W(kind_dict, cls):
    return cls.model_validate(kind_dict)


def test_resonator_frequency_response():
    f = weight_filter(W({"resonator": {"gain": 500.0, "omega": 3.0}}, ResonatorWeight), name="x")
    assert f.order == 2 and f.state_names == ("x_res1", "x_res2")
    assert_allclose(f.frequency_response(np.array([1.0])), [500.0 / 8.0], rtol=1e-12)
    assert_allclose(f.frequency_response(OMEGAS), 500.0 / (9.0 - OMEGAS**2), rtol=1e-10)


def test_integrator_frequency_response():
    f = weight_filter(W({"integrator": {"gain": 20.0}}, IntegratorWeight), name="z")
    assert f.order == 1 and f.state_names == ("z_int",)
    assert_allclose(f.frequency_response(OMEGAS), 20.0 / (1j * OMEGAS), rtol=1e-12)


def test_lead_frequency_response():
    f = weight_filter(W({"lead": {"zero_tau": 0.03, "pole_tau": 0.0015}}, LeadWeight), name="thrust")
    assert f.order == 1
    assert_allclose(f.D, 20.0, rtol=1e-12)
    assert_allclose(f.A, [[-1 / 0.0015]], rtol=1e-12)  # the 667 rad/s input-filter pole
    s = 1j * OMEGAS
    assert_allclose(f.frequency_response(OMEGAS), (0.03 * s + 1) / (0.0015 * s + 1), rtol=1e-12)


@pytest.mark.parametrize("num, den", [([500.0], [1.0, 0.0, 9.0]), ([2.0, 3.0], [1.0, 4.0, 5.0]),
                                      ([0.03, 1.0], [0.0015, 1.0]), ([1.0, -2.0, 7.0], [2.0, 1.0, 3.0]),
                                      ([0.0, 1.0], [1.0, 1.0])])
def test_tf_frequency_response(num, den):
    f = weight_filter(W({"tf": {"num": num, "den": den}}, TfWeight), name="q")
    assert f.order == len(den) - 1
    s = 1j * OMEGAS
    expect = np.polyval(num, s) / np.polyval(den, s)
    assert_allclose(f.frequency_response(OMEGAS), expect, rtol=1e-9)


def test_resonator_integrator_frequency_response():
    f = weight_filter(W({"resonator_integrator": {"gain": 500.0, "omega": 3.0, "integral_gain": 12.0}},
                        ResonatorIntegratorWeight), name="x")
    assert f.order == 3
    expect = 500.0 / (9.0 - OMEGAS**2) + 12.0 / (1j * OMEGAS)
    assert_allclose(f.frequency_response(OMEGAS), expect, rtol=1e-10)


def test_constant_weight_filter():
    f = weight_filter(70.0, name="roll")
    assert f.order == 0 and f.state_names == ()
    assert_allclose(f.frequency_response(OMEGAS), np.full(OMEGAS.shape, 70.0), rtol=0, atol=0)


def test_filter_bank_is_diagonal_of_the_weights(fslqr):
    b = fslqr.bank
    assert b.A_q.shape == (5, 5) and b.B_q.shape == (5, 16) and b.C_q.shape == (16, 5) and b.D_q.shape == (16, 16)
    assert b.A_r.shape == (4, 4) and b.B_r.shape == (4, 4) and b.C_r.shape == (4, 4) and b.D_r.shape == (4, 4)
    assert b.q_names == ("x_res1", "x_res2", "y_res1", "y_res2", "z_int")
    assert b.r_names == tuple(f"{u}_lead" for u in INPUT_NAMES)
    for w in (0.5, 3.7, 120.0):
        Pq = freq_resp(b.A_q, b.B_q, b.C_q, b.D_q, w)
        expect = np.diag([f.frequency_response(np.array([w]))[0] for f in b.state_filters])
        assert_allclose(Pq, expect, rtol=1e-10, atol=1e-12 * np.abs(expect).max())
        assert_allclose(Pq[0, 0], 500.0 / (9 - w**2), rtol=1e-10)
        assert_allclose(Pq[4, 4], 20.0 / (1j * w), rtol=1e-10)
        assert_allclose(Pq[6, 6], 70.0, rtol=1e-12)
        Pr = freq_resp(b.A_r, b.B_r, b.C_r, b.D_r, w)
        lead = (0.03j * w + 1) / (0.0015j * w + 1)
        assert_allclose(Pr, lead * np.eye(4), rtol=1e-10, atol=1e-12)


def test_augment_block_structure(fslqr):
    d = fslqr
    A_a, B_a, Q_a, R_a, N_a = augment(d.linear, d.bank)
    assert_allclose(A_a, d.A_a, rtol=0, atol=0)
    assert_allclose(A_a[:16, :16], d.linear.A, rtol=0, atol=0)
    assert_allclose(A_a[:16, 16:], 0.0, rtol=0, atol=0)
    assert_allclose(B_a[:16], d.linear.B, rtol=0, atol=0)
    assert_allclose(B_a[16:21], 0.0, rtol=0, atol=0)  # state filters are driven by the errors only
    assert_allclose(A_a[21:, :21], 0.0, rtol=0, atol=0)  # input filters by du only
    assert_allclose(N_a[:21], 0.0, rtol=0, atol=0)


# --------------------------------------------------------------------------- realization independence
def test_closed_loop_poles_do_not_depend_on_realization(fslqr):
    d_tf = design(cfg({"state_weights": {"x": {"tf": {"num": [500.0], "den": [1.0, 0.0, 9.0]}}}}))
    assert d_tf.augmented_states[16:18] == ("x_tf1", "x_tf2")
    assert_same_spectrum(sort_slowest_first(d_tf.closed_loop_poles), fslqr.closed_loop_poles, rtol=1e-6)


def test_constant_tf_weight_is_the_number_weight(fslqr):
    # {tf: {num: [k], den: [d]}} is the constant k/d: no filter state.  It used to get scipy's dummy
    # state (A = B = C = 0), an uncontrollable mode at s = 0 that made every such design fail
    # ("(A_bar, B_a) is not stabilizable: uncontrollable mode(s) 0").
    f = weight_filter(W({"tf": {"num": [40.0], "den": [2.0]}}, TfWeight), name="vx")
    assert f.order == 0 and f.state_names == ()
    assert_allclose(f.frequency_response(OMEGAS), np.full(OMEGAS.shape, 20.0), rtol=0, atol=0)
    d = design(cfg({"state_weights": {"vx": {"tf": {"num": [40.0], "den": [2.0]}}},
                    "input_weights": {"tau_z": {"tf": {"num": [0.03, 1.0], "den": [0.0015, 1.0]}}}}))
    assert d.augmented_states[:24] == fslqr.augmented_states[:24] and d.augmented_states[24] == "tau_z_tf1"
    assert_allclose(d.K, fslqr.K, rtol=1e-9, atol=1e-9 * np.abs(fslqr.K).max())
    # an input weight given as a constant tf is the number weight too
    d_num = design(cfg({"input_weights": {"tau_z": 2.0}}))
    d_tf = design(cfg({"input_weights": {"tau_z": {"tf": {"num": [2.0], "den": [1.0]}}}}))
    assert d_tf.augmented_states == d_num.augmented_states
    assert_allclose(d_tf.K, d_num.K, rtol=1e-9, atol=1e-9 * np.abs(d_num.K).max())


def test_all_weights_as_tf_give_same_controller(fslqr):
    tf_weights = {
        "state_weights": {
            "x": {"tf": {"num": [500.0], "den": [1.0, 0.0, 9.0]}},
            "y": {"tf": {"num": [500.0], "den": [1.0, 0.0, 9.0]}},
            "z": {"tf": {"num": [20.0], "den": [1.0, 0.0]}},
        },
        "input_weights": {u: {"tf": {"num": [0.03, 1.0], "den": [0.0015, 1.0]}} for u in INPUT_NAMES},
    }
    d_tf = design(cfg(tf_weights))
    assert_same_spectrum(d_tf.closed_loop_poles, fslqr.closed_loop_poles, rtol=1e-6)
    # the controller's transfer function e -> du is realization independent too
    for w in (0.3, 2.0, 50.0):  # not 3 rad/s: the resonator's pole
        assert_allclose(freq_resp(*d_tf.controller_ss(), w), freq_resp(*fslqr.controller_ss(), w),
                        rtol=1e-6, atol=1e-8 * np.abs(freq_resp(*fslqr.controller_ss(), w)).max())


def test_resonator_integrator_design_is_stable_and_larger():
    d = design(cfg({"state_weights": {"x": {"resonator_integrator": {"gain": 500.0, "omega": 3.0,
                                                                    "integral_gain": 10.0}}}}))
    assert d.K.shape == (4, 26)
    assert "x_int" in d.augmented_states
    assert np.all(d.closed_loop_poles.real < 0)


def test_small_but_nonzero_weights_are_detectable():
    """A weight of 1e-4 on x and y is a cost, not a zero: the test must not be fooled by ||A_bar|| ~ 2e5."""
    from poledrone.config.loader import config_from_dict

    d = design(config_from_dict({"controller": {"state_weights": {"x": 1e-4, "y": 1e-4}}}))
    assert d.closed_loop_poles.real.max() < 0
    assert d.controllability_augmented.rank == d.controllability_augmented.n == 21


# --------------------------------------------------------------------------- python-control cross-checks
# The design solves the Riccati equation with scipy and places the observer poles with a port
# of control.place's algorithm, so that a run need not import python-control; these tests hold
# every result to python-control's own.
@pytest.mark.parametrize("which", ["fslqr", "plain_lqr"])
def test_riccati_gain_matches_control_lqr(which, request):
    d = request.getfixturevalue(which)
    K_ctrl = np.asarray(control.lqr(d.A_a, d.B_a, d.Q_a, d.R_a, d.N_a)[0])
    # python-control uses slycot's sg02ad when slycot is installed: a different solver, so
    # the gains agree to the solvers' accuracy relative to the gain's size
    assert_allclose(d.K, K_ctrl, rtol=1e-8, atol=1e-8 * np.abs(K_ctrl).max())
    # without slycot python-control solves with scipy's pencil and QZ; ours is the Hamiltonian's
    # Schur form: the same subspace, the gains equal to rounding (measured 6.5e-14 and 8.2e-13 of
    # the gain's size); relative to the gain's size only: its smallest entries are rounding themselves
    X, _, K_sp = control.care(d.A_a, d.B_a, d.Q_a, d.R_a, d.N_a, method="scipy")
    assert_allclose(d.K, K_sp, rtol=0, atol=1e-11 * np.abs(K_sp).max())
    assert_allclose(lqr_gain(d.A_a, d.B_a, d.Q_a, d.R_a, d.N_a), d.K, rtol=0, atol=0)


def test_riccati_gain_solves_the_riccati_equation(fslqr):
    d = fslqr
    P = sla.solve_continuous_are(d.A_a, d.B_a, d.Q_a, d.R_a, s=d.N_a)
    res = d.A_a.T @ P + P @ d.A_a - (P @ d.B_a + d.N_a) @ d.K + d.Q_a
    assert np.abs(res).max() <= 1e-10 * np.abs(d.Q_a).max()
    assert_allclose(d.K, np.linalg.solve(d.R_a, d.B_a.T @ P + d.N_a.T), rtol=1e-12, atol=1e-12 * np.abs(d.K).max())


OBSERVER_POLES = [(-1.0, -2.0, -5.0, -12.0), (-10.0, -20.0, -50.0, -120.0), (-2 + 1j, -2 - 1j, -3.0, -4.0),
                  (-3 + 2j, -3 - 2j, -6 + 1j, -6 - 1j), (-4.0, -4.0, -6.0, -6.0), (-1.0, -1.5, -200.0, -300.0)]


@pytest.mark.parametrize("poles", OBSERVER_POLES)
def test_observer_gain_matches_control_place(poles):
    lin = linearize(PlantConfig().params())
    obs = design_observer(lin, poles)
    H_ctrl = np.asarray(control.place(obs.A_p.T, -obs.C_p.T, np.array(poles, complex))).T
    assert_allclose(obs.H, H_ctrl, rtol=1e-12, atol=1e-12 * np.abs(H_ctrl).max())


def _random_placement_case(seed):
    rng = np.random.default_rng(seed)
    n, m = [(4, 2), (5, 2), (6, 3), (3, 1), (4, 4), (5, 1)][seed % 6]
    A, B = rng.standard_normal((n, n)), rng.standard_normal((n, m))
    poles = list(-rng.uniform(0.5, 10.0, n))
    if n >= 4:  # one complex pair
        poles[:2] = [complex(-1.5, 2.0), complex(-1.5, -2.0)]
    return A, B, np.array(poles, complex)


@pytest.mark.parametrize("seed", range(12))
def test_place_matches_control_place_on_random_systems(seed):
    A, B, poles = _random_placement_case(seed)
    K = place(A, B, poles)
    K_ctrl = np.asarray(control.place(A, B, poles))
    assert_allclose(K, K_ctrl, rtol=1e-12, atol=1e-12 * np.abs(K_ctrl).max())
    assert_same_spectrum(np.linalg.eigvals(A - B @ K), poles, rtol=1e-6)


def test_place_rejects_what_control_place_rejects():
    A = np.diag([1.0, 2.0, 3.0])
    B = np.ones((3, 1))
    for poles in ([-1.0, -1.0, -2.0], [-1 + 1j, -2.0, -3.0], [-1.0, -2.0]):
        with pytest.raises(ValueError):
            control.place(A, B, poles)
        with pytest.raises(ValueError):
            place(A, B, poles)


def test_match_poles_pairs_by_least_total_distance():
    requested = np.array([-1.0, -2.0, -5.0, -12.0], complex)
    achieved = np.array([-12.0 + 1e-9j, -2.0000001, -1.0, -5.0], complex)
    assert_allclose(match_poles(requested, achieved), [-1.0, -2.0000001, -5.0, -12.0 + 1e-9j], rtol=0, atol=0)
    # greedy nearest-first would pair -1.9 with -2 and leave -10 for -1
    assert_allclose(match_poles(np.array([-1.0, -2.0]), np.array([-1.9, -10.0])), [-1.9, -10.0], rtol=0, atol=0)
    cost = np.abs(requested[:, None] - achieved[None, :])
    rows, cols = linear_sum_assignment(cost)
    assert_allclose(match_poles(requested, achieved), achieved[cols], rtol=0, atol=0)


TF_CASES = [([500.0], [1.0, 0.0, 9.0]), ([2.0, 3.0], [1.0, 4.0, 5.0]), ([0.03, 1.0], [0.0015, 1.0]),
            ([1.0, -2.0, 7.0], [2.0, 1.0, 3.0]), ([0.0, 1.0], [1.0, 1.0]), ([3.0], [2.0]),
            ([1e-16, 1.0, 2.0], [1.0, 3.0, 4.0]), ([1.0, 0.0, 0.0, 0.0], [1.0, 2.0, 3.0, 4.0]), ([0.0], [1.0, 1.0])]


@pytest.mark.parametrize("num, den", TF_CASES)
@pytest.mark.filterwarnings("ignore:Badly conditioned filter coefficients")
def test_tf2ss_is_scipy_tf2ss(num, den):
    from scipy.signal import tf2ss as scipy_tf2ss

    A, B, C, D = tf2ss(num, den)
    A_s, B_s, C_s, D_s = scipy_tf2ss(num, den)
    for mine, theirs in ((A, A_s), (B, B_s), (C, C_s)):
        assert mine.shape == theirs.shape
        assert_allclose(mine, theirs, rtol=0, atol=0)
    assert D == np.asarray(D_s).item()
