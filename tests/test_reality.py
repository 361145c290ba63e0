"""Reality effects: rotors, sample time, latency, wind, gusts, pushes; defaults unchanged; config errors."""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from conftest import CONFIGS, short
from poledrone.config.loader import load_config
from poledrone.control.design import design
from poledrone.experiment import run_experiment
from poledrone.model.names import IDX
from poledrone.model.plant import PlantParams, dynamics
from poledrone.model.pole import impulse_velocity_change
from poledrone.sim.actuators import mixer
from poledrone.sim.loop import SimulationError, closed_loop_derivative, loop_matrices, slopes, substeps_for
from poledrone.sim.simulate import prepare, simulate, simulate_batch

ROTORS = {"kind": "rotors", "layout": "x", "arm_length": 0.17, "yaw_moment_coefficient": 0.0244,
          "min_rotor_thrust": 0.0, "max_rotor_thrust": 12.5, "time_constant": 0.005}


def run(data=None, **kw):
    return run_experiment(short(data, **kw), write=False)


# --------------------------------------------------------------------------- defaults
def test_explicit_defaults_fly_exactly_the_thesis_loop():
    base = run(duration=1.0).result
    explicit = run({"plant": {"pole_mass": 0.0, "pole_kind": "point_mass"}, "actuators": {"kind": "ideal"},
                    "controller": {"delay": 0.0}, "disturbances": {"wind": {"force": [0.0, 0.0, 0.0]}}},
                   duration=1.0).result
    assert_array_equal(explicit.states, base.states)
    assert_array_equal(explicit.inputs, base.inputs)
    assert not (base.sampled or base.delayed or base.disturbed) and base.rotor_thrust is None


def test_logged_inputs_are_the_applied_control_law():
    """The logged du is C c + D e of the logged states (no second copy of the law in the code)."""
    c = short(duration=0.5)
    d = design(c)
    r = simulate(c, d)
    Ac, Bc, Cc, Dc = d.controller_ss()
    e = r.states.copy()
    e[:, [IDX["x"], IDX["y"], IDX["z"]]] -= r.reference
    assert_allclose(r.du, r.filter_states @ Cc.T + e @ Dc.T, rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------- rotors
@pytest.mark.parametrize("layout", ["x", "plus"])
def test_mixer_round_trip(layout):
    M = mixer(layout, arm_length=0.17, yaw_moment_coefficient=0.0244)
    rng = np.random.default_rng(0)
    for _ in range(10):
        wrench = np.array([rng.uniform(0, 20), *rng.uniform(-0.5, 0.5, 3)])
        f = np.linalg.solve(M, wrench)
        assert_allclose(M @ f, wrench, rtol=1e-13, atol=1e-14)
    # hover: equal thrusts; a pure roll torque: opposite pairs about the x axis
    assert_allclose(np.linalg.solve(M, [4.0, 0, 0, 0]), 1.0, rtol=1e-14)
    assert_allclose(M[0], 1.0)
    assert_allclose(M[3], 0.0244 * np.array([1, -1, 1, -1]))


def test_rotor_saturation_bounds_and_mixing():
    act = {**ROTORS, "max_rotor_thrust": 1.35, "time_constant": 0.0}  # hover needs 1.226 N per rotor
    o = run({"actuators": act, "reference": {"kind": "setpoint"}}, duration=2.0)
    r = o.result
    assert r.rotor_thrust.shape == (r.time.size, 4)
    assert np.all(r.rotor_thrust >= 0.0) and np.all(r.rotor_thrust <= 1.35)
    assert_allclose(r.rotor_thrust, np.clip(r.rotor_command, 0.0, 1.35), rtol=0, atol=0)
    M = mixer("x", arm_length=0.17, yaw_moment_coefficient=0.0244)
    assert_allclose(r.inputs, r.rotor_thrust @ M.T, rtol=1e-12, atol=1e-12)
    assert_allclose(r.rotor_command, r.command @ np.linalg.inv(M).T, rtol=1e-10, atol=1e-10)
    sat = np.mean(np.any((r.rotor_command <= 0.0) | (r.rotor_command >= 1.35), axis=1))
    assert 0.0 < sat == o.metrics.saturation_fraction
    assert o.metrics.max_rotor_thrust_N == pytest.approx(float(np.max(r.rotor_thrust)), rel=0, abs=0)


def test_rotor_lag_is_a_first_order_response():
    """Logged traces obey tau df/dt = sat(f_cmd) - f (trapezoid on the 1-ms grid), starting at hover."""
    tau = 0.02
    r = run({"actuators": {**ROTORS, "time_constant": tau}, "reference": {"kind": "setpoint"}}, duration=1.0).result
    assert r.status == "completed"
    f, target = r.rotor_thrust, np.clip(r.rotor_command, 0.0, 12.5)
    assert_allclose(f[0], 0.5 * 9.81 / 4, rtol=1e-12)
    dfdt = np.diff(f, axis=0) / 1e-3
    rhs = (0.5 * (target[1:] + target[:-1]) - 0.5 * (f[1:] + f[:-1])) / tau
    assert np.max(np.abs(dfdt)) > 1.0  # the rotors really move
    assert_allclose(dfdt, rhs, atol=2e-2 * np.max(np.abs(dfdt)))
    assert np.max(np.abs(f - target)) > 0.01  # and lag their commands


def test_lag_enters_the_stability_check():
    c_fast = short({"actuators": {**ROTORS, "time_constant": 1e-5}}, duration=0.2)
    p = prepare(c_fast, design(c_fast))
    assert p.fastest_mode >= 1e5 * 0.99 and p.substeps > 1  # |lambda| = 1/tau dominates


# --------------------------------------------------------------------------- digital control and latency
def test_held_command_is_piecewise_constant_and_changes_at_samples():
    r = run({"controller": {"sample_time": 0.003}}, duration=1.0).result
    assert r.status == "completed"
    cmd = r.command[:999].reshape(333, 3, 4)
    assert_array_equal(cmd, np.repeat(cmd[:, :1], 3, axis=1))  # constant over each 3-step sample
    assert np.all(np.any(cmd[1:, 0] != cmd[:-1, 0], axis=1))    # and new at every sample instant
    assert_array_equal(r.inputs, r.command)                      # ideal actuators, no delay
    # the filters step only at samples; a sample instant logs the state before its update
    f = r.filter_states[1:1000].reshape(333, 3, -1)
    assert_array_equal(f, np.repeat(f[:, :1], 3, axis=1))


def test_sampled_filters_are_the_exact_discretization():
    from scipy.signal import cont2discrete

    c = short({"controller": {"sample_time": 0.004}}, duration=0.2)
    d = design(c)
    m = loop_matrices(c, d)
    Ac, Bc, Cc, Dc = d.controller_ss()
    Ad, Bd, *_ = cont2discrete((Ac, Bc, Cc, Dc), 0.004, method="zoh")
    assert_allclose(m.Ac, Ad, rtol=1e-10, atol=1e-12)
    assert_allclose(m.Bc, Bd, rtol=1e-10, atol=1e-12)


def test_sampled_stability_check_linearizes_the_continuous_part_only():
    c = short({"controller": {"sample_time": 0.002}}, duration=0.2)
    p = prepare(c, design(c))
    assert_allclose(p.fastest_mode, math.sqrt(9.81 / 1.0), rtol=1e-4)  # the passive pole, nothing else moves
    assert p.substeps == 1


@pytest.mark.parametrize("sample_time", [None, 0.002])
def test_delayed_command_is_the_command_shifted(sample_time):
    ctrl = {"delay": 0.001 * 7}
    if sample_time:
        ctrl["sample_time"] = sample_time
    r = run({"controller": ctrl}, duration=0.5).result
    n = 7
    hover = np.array([0.5 * 9.81, 0, 0, 0])
    assert_array_equal(r.delayed_command[n:], r.command[:-n])
    assert_array_equal(r.delayed_command[:n], np.broadcast_to(hover, (n, 4)))
    assert_array_equal(r.inputs, r.delayed_command)
    assert r.delayed and not np.array_equal(r.command[:-n], r.command[n:])


def test_delay_breaks_the_thesis_design_beyond_its_margin():
    """Measured: 1 ms flies, 10 ms diverges (the loop's delay margin is 1.7 ms, README)."""
    assert run({"controller": {"delay": 0.001}}, duration=3.0).result.status == "completed"
    r = run({"controller": {"delay": 0.01}}, duration=3.0).result
    assert r.status == "diverged" and r.end_time < 1.0
    assert np.isfinite(r.states).all() and np.isfinite(r.filter_states).all()  # the non-finite row is not logged


# --------------------------------------------------------------------------- disturbances
def test_wind_enters_the_drone_and_the_massless_pole():
    c = short({"disturbances": {"wind": {"force": [0.5, -0.2, 0.1]}}}, duration=0.2)
    m = loop_matrices(c, design(c))
    F = np.array([0.5, -0.2, 0.1])
    assert_array_equal(m.force, F.reshape(1, 3))
    rng = np.random.default_rng(1)
    x = m.x0.copy()
    x[[IDX["roll"], IDX["pitch"]]] = rng.uniform(-0.3, 0.3, 2)
    x[[IDX["a"], IDX["va"], IDX["b"], IDX["vb"]]] = [0.2, 0.3, -0.1, 0.2]
    z3, z16 = np.zeros(3), np.zeros(16)
    calm = closed_loop_derivative(m, x, ref=z3, noise16=z16, force=np.zeros(3))
    windy = closed_loop_derivative(m, x, ref=z3, noise16=z16, force=F)
    acc = [IDX["vx"], IDX["vy"], IDX["vz"]]
    assert_allclose(windy[acc] - calm[acc], F / 0.5, rtol=1e-12)
    # the pole rows see the drone's total acceleration, wind included; they are linear in it, so the
    # wind's share is the same at any thrust: compare with the model's own rows
    plant = PlantParams(mass=0.5, inertia=(3.2e-3, 3.2e-3, 5.5e-3), pole_length=1.0, gravity=9.81)
    u = np.array([0.5 * 9.81, 0, 0, 0])
    rows = [IDX["va"], IDX["vb"]]
    share = dynamics(x[:16], u, plant, force=F)[rows] - dynamics(x[:16], u, plant)[rows]
    assert np.all(np.abs(share) > 0.1)
    assert_allclose(windy[rows] - calm[rows], share, rtol=1e-10, atol=1e-12)
    # upright: the tip lags the drone, a'' = -F_x / m exactly
    up = closed_loop_derivative(m, m.x0, ref=z3, noise16=z16, force=F) - closed_loop_derivative(
        m, m.x0, ref=z3, noise16=z16, force=np.zeros(3))
    assert_allclose(up[rows], -F[:2] / 0.5, rtol=1e-12)


def test_wind_trace_and_metric_and_steady_offset():
    c = short({"disturbances": {"wind": {"force": [0.5, 0.0, 0.0]}},
               "reference": {"kind": "setpoint", "position": [0.0, 0.0, 0.0]}}, duration=20.0)
    o = run_experiment(c, write=False)
    r = o.result
    assert_array_equal(r.disturbance_force, np.broadcast_to([0.5, 0.0, 0.0], (r.time.size, 3)))
    assert o.metrics.max_disturbance_force_N == 0.5
    # the resonators have no pole at s = 0: x keeps the linear loop's steady offset, z (integrator) none
    d = design(c)
    A, B = d.linear.A, d.linear.B
    Ac, Bc, Cc, Dc = d.controller_ss()
    A_cl = np.block([[A + B @ Dc, B @ Cc], [Bc, Ac]])
    wind = np.zeros(A_cl.shape[0])
    wind[[IDX["vx"], IDX["va"]]] = 0.5 / 0.5, -0.5 / 0.5  # the drone's acceleration, the tip's lag
    steady = np.linalg.solve(A_cl, -wind)
    assert abs(steady[IDX["x"]]) > 0.5
    assert_allclose(r.states[-1, IDX["x"]], steady[IDX["x"]], atol=5e-3)
    assert_allclose(r.states[-1, IDX["pitch"]], steady[IDX["pitch"]], atol=1e-3)
    assert abs(r.states[-1, IDX["z"]]) < 1e-3


def test_seeded_gusts_are_reproducible_and_have_their_std():
    gusts = {"gusts": {"std": [0.3, 0.2, 0.1], "time_constant": 0.05}}
    a = run({"disturbances": gusts, "noise": {"seed": 5}}, duration=10.0).result
    b = run({"disturbances": gusts, "noise": {"seed": 5}}, duration=10.0).result
    other = run({"disturbances": gusts, "noise": {"seed": 6}}, duration=10.0).result
    assert_array_equal(a.disturbance_force, b.disturbance_force)
    assert_array_equal(a.states, b.states)
    assert not np.array_equal(a.disturbance_force, other.disturbance_force)
    assert_allclose(np.std(a.disturbance_force, axis=0), [0.3, 0.2, 0.1], rtol=0.15)
    g = a.disturbance_force[:, 0]
    lag = 50  # one correlation time: autocorrelation exp(-1)
    rho = np.corrcoef(g[:-lag], g[lag:])[0, 1]
    assert_allclose(rho, math.exp(-1), atol=0.1)


def test_gusts_do_not_change_the_measurement_noise():
    noise = {"seed": 2, "signals": {"a": {"std": 0.01}}}
    obs = {"poles": [-10.0, -20.0, -50.0, -120.0]}
    calm = short({"noise": noise, "observer": obs}, duration=0.5)
    gusty = short({"noise": noise, "observer": obs,
                   "disturbances": {"gusts": {"std": [0.1, 0.1, 0.1], "time_constant": 0.2}}}, duration=0.5)
    m_calm, m_gusty = loop_matrices(calm, design(calm)), loop_matrices(gusty, design(gusty))
    assert_array_equal(m_gusty.noise.values, m_calm.noise.values)  # the gusts draw after the noise
    assert np.all(np.std(m_gusty.force, axis=0) > 0.05)


def test_push_on_the_drone_is_an_exact_velocity_jump():
    push = {"pushes": [{"time": 0.1, "target": "drone", "impulse": [0.05, 0.0, 0.02]}]}
    calm = run({"reference": {"kind": "setpoint"}}, duration=0.3).result
    pushed = run({"reference": {"kind": "setpoint"}, "disturbances": push}, duration=0.3).result
    k = 100
    assert_array_equal(pushed.states[:k], calm.states[:k])
    jump = pushed.states[k] - calm.states[k]
    assert_allclose(jump[[IDX["vx"], IDX["vz"]]], [0.05 / 0.5, 0.02 / 0.5], rtol=1e-12)
    # the massless pole's tip keeps its velocity across the rod (nearly upright: va jumps by about -dvx)
    p = loop_matrices(short(duration=0.3), design(short(duration=0.3))).p
    want = impulse_velocity_change(calm.states[k], p, [0.05, 0.0, 0.02], "drone")
    assert_allclose(jump[[IDX["vx"], IDX["vy"], IDX["vz"], IDX["va"], IDX["vb"]]], want, rtol=1e-9, atol=1e-15)
    assert_allclose(jump[IDX["va"]], -jump[IDX["vx"]], rtol=1e-3)
    assert_allclose(np.delete(jump, [IDX["vx"], IDX["vy"], IDX["vz"], IDX["va"], IDX["vb"]]), 0.0, atol=1e-12)


def test_push_on_a_pole_with_mass_conserves_its_momentum_change():
    data = {"plant": {"pole_mass": 0.1, "pole_kind": "uniform_rod"}, "reference": {"kind": "setpoint"},
            "disturbances": {"pushes": [{"time": 0.05, "target": "pole", "impulse": [0.02, 0.0, 0.0]}]}}
    r = run(data, duration=0.3).result
    assert r.status == "completed"
    calm = run({k: v for k, v in data.items() if k != "disturbances"}, duration=0.3).result
    jump = r.states[50] - calm.states[50]
    # linear momentum (M + m_p) vx + m_p (l_c/L) va changes by the impulse (upright: d zeta = 0)
    assert_allclose(0.6 * jump[IDX["vx"]] + 0.1 * 0.5 * jump[IDX["va"]], 0.02, rtol=1e-10)


# --------------------------------------------------------------------------- pole with mass in the loop
def test_heavy_pole_designed_on_light_model_and_hover_feed_forward():
    heavy = short({"plant": {"pole_mass": 0.1, "pole_kind": "uniform_rod"}}, duration=0.5)
    light = short({"plant": {"pole_mass": 0.1, "pole_kind": "uniform_rod"}, "design_plant": {"pole_mass": 0.0}},
                  duration=0.5)
    d_heavy, d_light = design(heavy), design(light)
    assert not np.allclose(d_heavy.linear.A, d_light.linear.A)
    assert_allclose(d_heavy.linear.u_eq[0], 0.6 * 9.81)
    assert_allclose(loop_matrices(light, d_light).ustar[0], 0.5 * 9.81)
    assert simulate(heavy, d_heavy).status == "completed"


# --------------------------------------------------------------------------- batches and the stability check
def test_batch_of_reality_runs_equals_single_runs():
    data = {"actuators": ROTORS, "controller": {"sample_time": 0.002, "delay": 0.001},
            "disturbances": {"gusts": {"std": [0.1, 0.1, 0.05], "time_constant": 0.3}},
            "plant": {"pole_mass": 0.05}}
    items = []
    for seed in (1, 2):
        c = short({**data, "noise": {"seed": seed}}, duration=0.5)
        items.append((c, design(c)))
    batch = simulate_batch(items)
    for (c, d), b in zip(items, batch):
        single = simulate(c, d)
        assert_array_equal(single.states, b.states)
        assert_array_equal(single.rotor_thrust, b.rotor_thrust)
    assert not np.array_equal(batch[0].states, batch[1].states)


@pytest.mark.parametrize("extra", [
    {},
    {"controller": {"kind": "fslqr", "sample_time": 0.002}},
    {"controller": {"kind": "fslqr", "delay": 0.002}},
    {"actuators": ROTORS},
    {"observer": {"poles": [-20, -21, -22, -23]}, "controller": {"kind": "fslqr", "feedback": "observer"}},
], ids=["continuous", "sampled", "delayed", "rotors", "observer"])
def test_stability_check_slopes_are_the_closed_loop_derivative(extra):
    """fastest_mode linearizes through the integrator (zero steps); it must see the same dynamics as
    closed_loop_derivative, column by column, with noise and wind."""
    c = short(extra, duration=0.2)
    m = loop_matrices(c, design(c))
    rng = np.random.default_rng(5)
    X = m.x0[:, None] + rng.normal(0, 0.05, (m.x0.size, 6))
    noise, force = rng.normal(0, 0.01, 16), np.array([0.3, -0.2, 0.1])
    got = slopes(m, X, noise16=noise, force=force)
    want = np.column_stack([closed_loop_derivative(m, X[:, k], ref=np.zeros(3), noise16=noise, force=force)
                            for k in range(X.shape[1])])
    assert np.all(np.isfinite(want)) and np.abs(want).max() > 0.1
    assert_array_equal(got, want)


def test_unknown_fastest_mode_is_refused_never_integrated_unchecked():
    with pytest.raises(SimulationError, match="stability cannot be established"):
        substeps_for(float("inf"), 1e-3)
    with pytest.raises(SimulationError):
        substeps_for(float("nan"), 1e-3)


# --------------------------------------------------------------------------- configs and errors
@pytest.mark.parametrize("override, key", [
    ("controller.sample_time=0.0015", "controller.sample_time"),
    ("controller.delay=0.0005", "controller.delay"),
    ("controller.delay=-0.01", "controller.delay"),
    ("actuators={kind: rotors, min_rotor_thrust: 2.0, max_rotor_thrust: 1.0}", "max_rotor_thrust"),
    ("actuators={kind: rotors, max_rotor_thrust: 1.0}", "actuators.max_rotor_thrust"),
    ("actuators={kind: rotors, time_constant: -0.1}", "actuators.time_constant"),
    ("actuators={kind: propellers}", "actuators"),
    ("plant.pole_mass=-0.1", "plant.pole_mass"),
    ("plant.pole_kind=cone", "plant.pole_kind"),
    ("disturbances.pushes=[{time: 1.0005, impulse: [1, 0, 0]}]", "disturbances.pushes.0.time"),
    ("disturbances.pushes=[{time: 1.0, target: pole, impulse: [1, 0, 0]}]", "disturbances.pushes.0.target"),
    ("disturbances.gusts={std: [0.1, 0.1], time_constant: 0.5}", "disturbances.gusts.std"),
    ("disturbances.wind.force=[0.5, 0, .nan]", "disturbances.wind.force"),
])
def test_bad_reality_keys_exit_2_naming_the_key(override, key, tmp_path):
    from typer.testing import CliRunner

    from poledrone.cli import app

    r = CliRunner().invoke(app, ["validate", str(CONFIGS / "circle.yaml"), "--set", override])
    assert r.exit_code == 2, r.output
    assert key in r.output


@pytest.mark.parametrize("path", sorted((CONFIGS / "reality").glob("*.yaml")), ids=lambda p: p.stem)
def test_reality_configs_validate(path):
    load_config(path)


def test_run_file_records_the_reality_traces(tmp_path):
    from typer.testing import CliRunner

    from poledrone.cli import app

    out = tmp_path / "r.h5"
    r = CliRunner().invoke(app, ["run", str(CONFIGS / "reality" / "circle_reality.yaml"), "--out", str(out),
                                 "--set", "simulation.duration=0.2"])
    assert r.exit_code in (0, 1), r.output
    with h5py.File(out) as f:
        names = set(f["traces"])
        metrics = dict(f["metrics"].attrs)
    assert {f"rotor_thrust_{k}" for k in range(1, 5)} <= names
    assert {"cmd_thrust", "cmd_tau_x", "delayed_cmd_thrust", "delayed_cmd_tau_z", "wind_fx", "wind_fy",
            "wind_fz", "rotor_command_1"} <= names
    assert {"max_rotor_thrust_N", "saturation_fraction", "max_disturbance_force_N"} <= set(metrics)


def test_sweep_table_has_the_reality_metric_columns():
    from poledrone.results.table import applicable_metrics

    plain = applicable_metrics(short())
    assert "max_rotor_thrust_N" not in plain and "max_disturbance_force_N" not in plain
    real = applicable_metrics(short({"actuators": ROTORS, "disturbances": {"wind": {"force": [0.1, 0, 0]}}}))
    assert {"max_rotor_thrust_N", "saturation_fraction", "max_disturbance_force_N"} <= set(real)
    o = run({"actuators": ROTORS, "disturbances": {"wind": {"force": [0.1, 0, 0]}}}, duration=0.2)
    assert set(o.metrics.flat()) - {"status"} <= set(real)


def _make_table_module():
    """results/reality/make_table.py (the README's reality table), imported by path."""
    import importlib.util

    path = CONFIGS.parent / "results" / "reality" / "make_table.py"
    spec = importlib.util.spec_from_file_location("make_table", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_reality_table_flies_each_row_again_with_the_mass_perturbed():
    """The table's reproducibility column rests on flights whose plant mass differs from the
    config's by each perturbation (relative), everything else equal (a config without a design
    plant is designed on the flown one, so its design follows)."""
    mt = _make_table_module()
    flights = mt._flights(CONFIGS / "circle.yaml", ("simulation.duration=0.2",))
    assert len(flights) == 1 + len(mt.PERTURBATIONS)
    masses = np.array([o.config.plant.mass for o in flights])
    assert_allclose(masses[1:] / masses[0] - 1.0, mt.PERTURBATIONS, rtol=0.2, atol=0.0)  # 1e-15: a few ulps
    assert [o.config.model_plant.mass for o in flights] == list(masses)
    assert len({o.config.model_dump_json(exclude={"plant"}) for o in flights}) == 1


def test_reality_table_spread_gives_the_range_or_the_counts():
    mt = _make_table_module()
    assert mt._spread(["0.156", "0.154", "0.166", "0.156"]) == "0.156 (from 0.154 to 0.166)"
    assert mt._spread(["9.50", "10.20", "9.10"]) == "9.50 (from 9.10 to 10.20)"  # by value, not as text
    assert mt._spread(["diverged", "diverged", "pole_dropped"]) == \
        "diverged (diverged 2 of 3, pole_dropped 1 of 3)"
