"""Closed-loop simulation: events, determinism, observer switch, design/plant split, batching."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from conftest import short
from poledrone.control.design import design
from poledrone.experiment import run_experiment
from poledrone.model.names import IDX
from poledrone.sim.simulate import simulate, simulate_batch, substeps_for

NOISE = {"seed": 3, "signals": {"a": {"psd": 1e-4, "sample_time": 0.01}, "b": {"std": 0.01}}}
OBSERVER = {"poles": [-10.0, -20.0, -50.0, -120.0], "initial_estimate": {"a": 0.02}}


def run(data=None, **kw):
    return run_experiment(short(data, **kw), write=False)


def test_hover_stays_at_hover():
    o = run({"reference": {"kind": "setpoint", "position": [0.0, 0.0, 0.0]}}, duration=1.0)
    assert o.result.status == "completed"
    assert_allclose(o.result.states, 0.0, atol=1e-12)
    assert_allclose(o.result.inputs[:, 0], 0.5 * 9.81, rtol=1e-12)


def test_pole_dropped_event_stops_and_keeps_the_trace():
    o = run({"simulation": {"duration": 3.0, "pole_limit_deg": 2.0}})
    r = o.result
    assert r.status == "pole_dropped"
    assert 0.5 < r.end_time < 3.0
    assert_allclose(r.time[-1], r.end_time)
    tilt = np.degrees(np.arcsin(np.hypot(r.states[:, IDX["a"]], r.states[:, IDX["b"]])))
    assert tilt[-1] >= 2.0 and np.all(tilt[:-1] < 2.0)
    assert o.metrics.status == "pole_dropped" and o.metrics.end_time_s == r.end_time


def test_out_of_bounds_event():
    o = run({"simulation": {"duration": 3.0, "bounds": {"x": [-0.1, 0.1]}}})
    assert o.result.status == "out_of_bounds"
    assert abs(o.result.states[-1, IDX["x"]]) > 0.1
    assert np.all(np.abs(o.result.states[:-1, IDX["x"]]) <= 0.1)
    assert "x" in o.result.message


def test_integrator_blow_up_is_diverged_not_a_dropped_pole():
    c = short({"controller": {"kind": "lqr"}, "reference": {"kind": "setpoint"}}, duration=0.5)
    d = design(c)
    forced = simulate_batch([(c, d)], substeps=1)[0]
    assert forced.status == "diverged"
    assert "not a physical failure" in forced.message
    auto = simulate(c, d)
    assert auto.status == "completed" and auto.substeps == substeps_for(auto.fastest_mode, c.simulation.dt) > 1
    assert "substeps" in auto.message
    assert auto.fastest_mode * auto.step <= 2.5


def test_fs_lqr_needs_no_substeps_at_1ms():
    r = run(duration=0.2).result
    assert r.substeps == 1
    assert 600 < r.fastest_mode < 800  # SPEC §5: fastest FS-LQR pole near 600-700 rad/s


def test_same_seed_same_traces_other_seed_other_noise():
    data = {"observer": OBSERVER, "noise": NOISE, "controller": {"feedback": "observer"}}
    a, b = run(data).result, run(data).result
    assert_array_equal(a.states, b.states)
    assert_array_equal(a.measurements, b.measurements)
    other = run({**data, "noise": {**NOISE, "seed": 4}}).result
    assert not np.array_equal(a.measurements[:, IDX["a"]], other.measurements[:, IDX["a"]])


def test_noise_statistics_follow_psd_over_sample_time():
    r = run({"observer": OBSERVER, "noise": NOISE}, duration=2.0).result
    n_a = r.measurements[:, IDX["a"]] - r.states[:, IDX["a"]]
    held = n_a[::10]  # sample time 10 ms = 10 steps
    assert_allclose(np.std(held), math.sqrt(1e-4 / 0.01), rtol=0.15)
    blocks = n_a[:2000].reshape(200, 10)
    assert_allclose(blocks, np.repeat(blocks[:, :1], 10, axis=1), atol=1e-12)  # held for 10 steps
    n_b = r.measurements[:, IDX["b"]] - r.states[:, IDX["b"]]
    assert_allclose(np.std(n_b), 0.01, rtol=0.1)


def test_observer_switch():
    base = {"observer": OBSERVER, "noise": NOISE}
    truth = run({"observer": OBSERVER}).result
    state_fb = run(base).result
    obs_fb = run({**base, "controller": {"feedback": "observer"}}).result
    # feedback: state -> noise reaches only the observer: the flight is the noise-free one
    assert_array_equal(state_fb.states, truth.states)
    assert not np.array_equal(state_fb.estimates, truth.estimates)
    # feedback: observer -> the controller flies on the (noisy) estimates
    assert np.max(np.abs(obs_fb.states[:, IDX["a"]] - truth.states[:, IDX["a"]])) > 1e-4
    assert obs_fb.estimates.shape == (obs_fb.time.size, 4)


def test_observer_estimate_converges_without_noise():
    r = run({"observer": OBSERVER, "reference": {"kind": "setpoint"}}).result
    err = np.abs(r.estimates[:, 0] - r.states[:, IDX["a"]])
    assert_allclose(err[0], 0.02, rtol=1e-12)
    assert err[-1] < 1e-4


def test_design_plant_split_z_integrator_removes_mass_error():
    def final_z_error(kind, mass):
        o = run({"controller": {"kind": kind}, "reference": {"kind": "setpoint"}, "plant": {"mass": mass},
                 "design_plant": {"mass": 0.5}}, duration=8.0)
        assert o.result.status == "completed"
        assert_allclose(o.result.inputs[0, 0], 0.5 * 9.81 + o.result.du[0, 0])  # feed-forward from the model
        return o.result.states[-1, IDX["z"]] - 1.0

    fs_nominal, fs_heavy = final_z_error("fslqr", 0.5), final_z_error("fslqr", 0.6)
    lqr_nominal, lqr_heavy = final_z_error("lqr", 0.5), final_z_error("lqr", 0.6)
    assert abs(fs_heavy - fs_nominal) < 2e-3        # the integrator absorbs a 20 % mass error
    assert abs(lqr_heavy - lqr_nominal) > 0.05      # plain LQR sags under the unmodelled weight


def test_batch_equals_single_runs():
    configs = [short({"controller": {"state_weights": {"x": {"resonator": {"gain": g, "omega": 3.0}}}}}, duration=1.0)
               for g in (300.0, 500.0, 800.0)]
    items = [(c, design(c)) for c in configs]
    batch = simulate_batch(items)
    for (c, d), b in zip(items, batch):
        single = simulate(c, d)
        assert_array_equal(single.states, b.states)
        assert single.status == b.status
    assert not np.array_equal(batch[0].states, batch[2].states)


def test_batch_refuses_mixed_shapes():
    a = short(duration=0.5)
    b = short({"controller": {"kind": "lqr"}}, duration=0.5)
    with pytest.raises(ValueError):
        simulate_batch([(a, design(a)), (b, design(b))])


def test_initial_state_by_name():
    r = run({"simulation": {"initial_state": {"a": 0.05, "z": 0.3}}, "reference": {"kind": "setpoint"}},
            duration=0.5).result
    assert r.states[0, IDX["a"]] == 0.05 and r.states[0, IDX["z"]] == 0.3


def test_batched_members_keep_their_own_bounds():
    free = short(duration=3.0)
    boxed = short({"simulation": {"duration": 3.0, "bounds": {"x": [-0.1, 0.1]}}})
    batch = simulate_batch([(free, design(free)), (boxed, design(boxed))])
    assert [r.status for r in batch] == ["completed", "out_of_bounds"]


ROTORS = {"kind": "rotors", "layout": "x", "arm_length": 0.17, "yaw_moment_coefficient": 0.0244,
          "min_rotor_thrust": 0.0, "max_rotor_thrust": 12.5}
LOGGED = ("time", "states", "inputs", "du", "measurements", "filter_states", "command", "delayed_command",
          "rotor_thrust", "rotor_command", "disturbance_force")


def _lane(*, tau=0.005, z_max=5.0, push=(0.0, 0.0), limit=60.0):
    return short({"actuators": {**ROTORS, "time_constant": tau},
                  "controller": {"kind": "fslqr", "sample_time": 0.002, "delay": 0.005},
                  "noise": {"seed": 3, "signals": {"x": {"psd": 1e-5, "sample_time": 0.004},
                                                   "roll": {"psd": 1e-6, "sample_time": 0.003}}},
                  "disturbances": {"pushes": [{"time": push[0], "target": "drone", "impulse": [push[1], 0.0, 0.0]}]},
                  "simulation": {"bounds": {"z": [-1.0, z_max]}, "pole_limit_deg": limit}}, duration=1.0)


@pytest.mark.parametrize("substeps", [None, 1])
def test_a_batch_whose_lanes_stop_at_different_steps_equals_its_single_runs(substeps):
    """Eight lanes (the SIMD path) that complete, drop the pole, leave their bounds or diverge at
    different steps, with a sampled and delayed controller, rotors, pushes and noise: every logged
    array, the last rows included, equals the lane flown alone, bit for bit."""
    lanes = [_lane(), _lane(tau=0.0002), _lane(z_max=0.3), _lane(push=(0.0, 0.6), limit=8.0), _lane(limit=0.5),
             _lane(tau=0.0003, z_max=0.2), _lane(push=(0.25, 0.5), limit=8.0), _lane(push=(0.999, 0.3))]
    items = [(c, design(c)) for c in lanes]
    batch = simulate_batch(items, substeps=substeps)
    assert len({r.status for r in batch}) >= 3 and len({r.time.size for r in batch}) >= 5  # stops at 5+ steps
    for got, item in zip(batch, items):
        alone = simulate_batch([item], substeps=substeps or batch[0].substeps)[0]
        assert (got.status, got.end_time, got.message) == (alone.status, alone.end_time, alone.message)
        for name in LOGGED:
            assert_array_equal(getattr(got, name), getattr(alone, name), err_msg=name)


def test_logged_offsets_are_the_plain_differences_and_the_grid_is_shared_read_only():
    """du, command and delayed command come from the kernel's log: du is inputs - u* to the bit
    (a delayed, sampled loop with rotors); time and reference are read-only slices of one grid."""
    items = [(c, design(c)) for c in (_lane(), _lane(z_max=0.3))]
    batch = simulate_batch(items)
    ustar = np.array([0.5 * 9.81, 0.0, 0.0, 0.0])  # short(): the thesis drone's 0.5 kg at hover
    for r in batch:
        assert_array_equal(r.du, r.inputs - ustar)
        assert_array_equal(r.delayed_command[:3], np.broadcast_to(ustar, (3, 4)))  # du = 0 before the first
        assert not (r.time.flags.writeable or r.reference.flags.writeable)
    short_run, long_run = sorted(batch, key=lambda r: r.time.size)
    assert short_run.time.size < long_run.time.size
    assert np.shares_memory(short_run.reference, long_run.reference)
    assert_array_equal(short_run.reference, long_run.reference[:short_run.time.size])


def test_runs_without_pushes_use_a_kernel_compiled_without_the_impulse_code(monkeypatch):
    """No push in the batch: the kernel gets no push table (numba prunes the impulse code); a pushed
    loop's stability pre-check passes an empty table, so it shares the run's specialization."""
    from numba import types

    from poledrone.sim import kernel
    from poledrone.sim.layout import N_PUSH_COLS
    from poledrone.sim.loop import fastest_mode, lanes, loop_matrices

    plain, pushed = short({}, duration=0.2), _lane(push=(0.01, 0.2))
    loops = {name: loop_matrices(c, design(c)) for name, c in (("plain", plain), ("pushed", pushed))}
    assert lanes([loops["plain"]] * 2)["pushes"] is None
    assert lanes([loops["pushed"]] * 2)["pushes"].shape == (2, 1, N_PUSH_COLS)
    tables, real = [], kernel.integrate
    monkeypatch.setattr(kernel, "integrate", lambda **kw: (tables.append(kw["pushes"]), real(**kw))[1])
    fastest_mode(loops["pushed"])
    fastest_mode(loops["plain"])
    assert tables[0].shape[1:] == (0, N_PUSH_COLS) and tables[1] is None
    monkeypatch.undo()
    simulate(plain, design(plain))
    simulate(pushed, design(pushed))
    at = list(inspect.signature(kernel.integrate.py_func).parameters).index("pushes")
    assert {type(sig[at]) for sig in kernel.integrate.signatures} >= {types.NoneType, types.Array}


def test_noise_is_held_over_each_rk4_step(monkeypatch):
    """The step from t_k to t_k+1 sees only sample k: changing sample j leaves the trace up to t_j unchanged."""
    import poledrone.sim.loop as loop
    from poledrone.sim.noise import NoiseSchedule, noise_schedule

    data = {"observer": OBSERVER, "noise": {"seed": 1, "signals": {"a": {"std": 0.01}}}}
    config = short(data, duration=0.1)
    d = design(config)
    base = simulate(config, d)
    j = 50

    def bumped(noise, *, duration, dt, rng=None):
        s = noise_schedule(noise, duration=duration, dt=dt, rng=rng)
        values = s.values.copy()
        values[j] += 1.0
        return NoiseSchedule(channels=s.channels, sample_times=s.sample_times, std=s.std, values=values)

    monkeypatch.setattr(loop, "noise_schedule", bumped)
    other = simulate(config, d)
    assert_array_equal(other.estimates[: j + 1], base.estimates[: j + 1])
    assert not np.array_equal(other.estimates[j + 1], base.estimates[j + 1])


def test_too_stiff_loop_is_refused_with_a_reason():
    from poledrone.sim.simulate import SimulationError

    c = short({"observer": {"poles": [-1e9, -2e9, -5.0, -12.0]}}, duration=0.5)
    with pytest.raises(SimulationError, match="substeps"):
        simulate(c, design(c))


def test_end_of_step_checks_judge_and_log_each_running_lane():
    """kernel.check_and_log after step 3 (rows 0..3 logged): every state row counts for finiteness
    (a controller state too), then the pole limit, then the bounds (the states out of bounds as a
    bit mask); a lane that stopped is left alone.  Without a log (states None) it judges alike."""
    from poledrone.sim import kernel
    from poledrone.sim.layout import COMPLETED, DIVERGED, OUT_OF_BOUNDS, P_A, P_B, POLE_DROPPED, RUNNING

    n_tot, nb, step = 20, 10, 3
    X = np.full((n_tot, nb), 0.01)
    X[17, 1] = np.nan         # a controller state
    X[19, 2] = -np.inf        # the last row
    X[P_A, 3], X[P_B, 3] = 0.6, 0.8   # a^2 + b^2 = 1 >= the limit
    X[IDX["x"], 4] = 2.0      # above its bound
    X[IDX["z"], 5] = -2.0     # below its bound
    X[IDX["x"], 7], X[IDX["z"], 7] = 2.0, -2.0     # two states out: both bits
    X[IDX["y"], 8], X[IDX["vz"], 8] = np.nan, 5.0  # not finite and out of bounds: diverged, no bits
    X[P_A, 9], X[P_B, 9], X[IDX["x"], 9] = 0.6, 0.8, 2.0  # the pole and out of bounds: dropped, no bits
    lim = kernel.Limits(pole_lim2=np.full(nb, 0.9), lo=np.full((16, nb), -1.0), hi=np.full((16, nb), 1.0))
    status = np.full(nb, RUNNING, np.int64)
    status[6] = COMPLETED     # stopped before: neither judged nor logged
    n_valid = np.zeros(nb, np.int64)
    n_valid[6] = 2
    states = np.full((nb, 10, n_tot), -7.0)
    start = status.copy(), n_valid.copy()
    outside = np.zeros(nb, np.int64)
    running = kernel.check_and_log(X, step, lim, status, n_valid, outside, states, np.full((2, nb), np.nan))
    assert running == 1
    assert_array_equal(status, [RUNNING, DIVERGED, DIVERGED, POLE_DROPPED, OUT_OF_BOUNDS, OUT_OF_BOUNDS, COMPLETED,
                                OUT_OF_BOUNDS, DIVERGED, POLE_DROPPED])
    assert_array_equal(n_valid[1:], [step + 1, step + 1, step + 2, step + 2, step + 2, 2, step + 2, step + 1, step + 2])
    assert_array_equal(outside, [0, 0, 0, 0, 1 << IDX["x"], 1 << IDX["z"], 0, (1 << IDX["x"]) | (1 << IDX["z"]), 0, 0])
    unlogged = start[0].copy(), start[1].copy(), np.zeros(nb, np.int64)
    assert kernel.check_and_log(X, step, lim, unlogged[0], unlogged[1], unlogged[2], None, np.zeros((2, nb))) == running
    assert_array_equal(unlogged[0], status)
    assert_array_equal(unlogged[1], n_valid)
    assert_array_equal(unlogged[2], outside)
    for b in (0, 3, 4, 5, 7, 9):  # running or stopped at this row: the row is logged
        assert_array_equal(states[b, step + 1], X[:, b])
    assert (states[6] == -7.0).all() and (states[:, step + 2:] == -7.0).all()


def test_prepare_many_is_prepare_of_each_point():
    """The batched stability pre-check gives every loop the fastest mode it has alone, bit for bit
    (one design or one per point, two structures in one call; a point that cannot be prepared gets
    its exception in its place: tests/test_sweep.py, a failing loop)."""
    import poledrone.sim.simulate as sim
    from poledrone.sim.simulate import SimulationError, prepare, prepare_many

    fixed = [short({"design_plant": {"mass": 0.5}, "plant": {"mass": m}}, duration=0.2) for m in (0.4, 0.55)]
    own = [short({"plant": {"mass": m}}, duration=0.2) for m in (0.45, 0.6)]
    observed = [short({"observer": {"poles": [-1.0, -2.0, -5.0, -12.0]}, "plant": {"mass": m}}, duration=0.2)
                for m in (0.5, 0.52)]
    stiff = short({"observer": {"poles": [-1e9, -2e9, -5e9, -1.2e10]}}, duration=0.2)
    configs = [fixed[0], observed[0], own[0], stiff, fixed[1], own[1], observed[1]]
    items = [(c, design(c)) for c in configs]
    runs = prepare_many(items)
    for (c, d), run in zip(items, runs):
        try:
            alone = prepare(c, d)
        except SimulationError as exc:
            assert isinstance(run, SimulationError) and str(run) == str(exc)
            continue
        assert run.fastest_mode == alone.fastest_mode and run.substeps == alone.substeps
    assert runs[3].substeps > 1000  # the stiff loop: prepared, refused when simulated

    def broken(mats):
        raise np.linalg.LinAlgError("eigenvalues did not converge")

    # the batched call failing for a group: each of its loops is checked alone
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sim, "fastest_modes", broken)
        again = prepare_many(items[:3])
    assert [r.fastest_mode for r in again] == [r.fastest_mode for r in runs[:3]]


def test_filter_slopes_are_the_folded_controller():
    """The kernel drives the input filters by the command du it computes (Design.controller_parts);
    the filters' slopes must equal the folded controller's dc/dt = Ac c + Bc e (Design.controller_ss)
    at any state, e the state minus the position reference."""
    from poledrone.sim.loop import closed_loop_derivative, loop_matrices

    c = short(None, duration=0.2)
    d = design(c)
    m = loop_matrices(c, d)
    Ac, Bc, _, _ = d.controller_ss()
    nc = Ac.shape[0]
    assert nc == 9 and np.abs(m.Ec).max() > 0  # FS-LQR: input filters driven by du
    rng = np.random.default_rng(11)
    ref = np.array([0.3, -0.2, 0.1])
    for _ in range(4):
        X = m.x0 + rng.normal(0, 0.1, m.x0.size)
        e = X[:16].copy()
        e[[IDX["x"], IDX["y"], IDX["z"]]] -= ref
        got = closed_loop_derivative(m, X, ref=ref, noise16=np.zeros(16))[16:16 + nc]
        want = Ac @ X[16:16 + nc] + Bc @ e
        assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
