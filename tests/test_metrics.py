"""Each metric on a synthetic trace whose answer is known."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from poledrone.config.loader import config_from_dict
from poledrone.results.metrics import compute_metrics
from poledrone.model.names import IDX
from poledrone.sim.simulate import SimResult

DT = 0.01
T = np.arange(0, 1001) * DT  # 0 .. 10 s


def trace(*, states=None, inputs=None, du=None, reference=None, estimates=None, status="completed"):
    n = T.size
    states = np.zeros((n, 16)) if states is None else states
    du = np.zeros((n, 4)) if du is None else du
    inputs = (du + np.array([4.905, 0, 0, 0])) if inputs is None else inputs
    reference = np.zeros((n, 3)) if reference is None else reference
    return SimResult(time=T, states=states, inputs=inputs, du=du, reference=reference, measurements=states,
                     estimates=estimates, filter_states=np.zeros((n, 0)), filter_names=(), status=status,
                     end_time=float(T[-1]), message="", substeps=1, step=DT, fastest_mode=1.0)


def cfg(reference: dict, **sim):
    return config_from_dict({"reference": reference, "simulation": {"duration": 10.0, "dt": DT, **sim}})


SETPOINT = {"kind": "setpoint", "position": [1.0, 1.0, 1.0]}


def test_angle_peaks_tilt_and_pole():
    x = np.zeros((T.size, 16))
    x[:, IDX["roll"]] = 0.1 * np.sin(np.pi * T / 2)       # peak 0.1 rad at t = 1
    x[:, IDX["pitch"]] = -0.2                              # constant
    x[:, IDX["yaw"]] = 0.05 * T / 10
    x[:, IDX["a"]], x[:, IDX["b"]] = 0.3, -0.4             # |offset| 0.5 m on L = 1 m
    m = compute_metrics(trace(states=x), config=cfg(SETPOINT))
    assert_allclose(m.max_abs_roll_deg, math.degrees(0.1), rtol=1e-12)
    assert_allclose(m.max_abs_pitch_deg, math.degrees(0.2), rtol=1e-12)
    assert_allclose(m.max_abs_yaw_deg, math.degrees(0.05), rtol=1e-12)
    roll_at_peak = 0.1 * np.sin(np.pi * T / 2)
    expected_tilt = np.degrees(np.max(np.arccos(np.cos(roll_at_peak) * np.cos(0.2))))
    assert_allclose(m.max_tilt_deg, expected_tilt, rtol=1e-9)
    assert m.max_tilt_deg > m.max_abs_pitch_deg
    assert_allclose(m.max_pole_tilt_deg, 30.0, rtol=1e-12)
    assert_allclose(m.max_pole_axis_deg, math.degrees(math.asin(0.4)), rtol=1e-12)


def test_thrust_torque_and_energy():
    du = np.zeros((T.size, 4))
    du[:, 0] = 1.0
    du[:, 2] = np.where(T > 5, -0.03, 0.01)
    m = compute_metrics(trace(du=du), config=cfg(SETPOINT))
    assert_allclose(m.max_thrust_N, 5.905, rtol=1e-12)
    assert_allclose(m.min_thrust_N, 5.905, rtol=1e-12)
    assert_allclose(m.max_abs_torque_Nm, 0.03, rtol=1e-12)
    # int |du|^2 dt: 1 over 10 s, plus 1e-4 over ~5 s and 9e-4 over ~5 s (trapezoid at the jump)
    expected = np.sum(0.5 * (np.sum(du**2, 1)[1:] + np.sum(du**2, 1)[:-1]) * DT)
    assert_allclose(m.control_energy, expected, rtol=1e-12)
    assert_allclose(m.control_energy, 10.0 + 5e-4 + 4.5e-3, rtol=1e-3)


@pytest.mark.parametrize("column", [1, 2, 3])
def test_a_nan_torque_in_any_column_gives_a_nan_peak(column):
    du = np.zeros((T.size, 4))
    du[:, 1:] = 0.01
    du[-1, column] = np.nan  # inf - inf in the last logged row of a diverged run
    m = compute_metrics(trace(du=du), config=cfg(SETPOINT))
    assert math.isnan(m.max_abs_torque_Nm)


def test_circle_radius_phase_and_error():
    w, R, r, lag = 3.0, 0.5, 0.45, math.radians(10.0)
    ref = np.column_stack([R * np.sin(w * T), R * np.cos(w * T), np.ones(T.size)])
    x = np.zeros((T.size, 16))
    x[:, IDX["x"]] = r * np.sin(w * T - lag)
    x[:, IDX["y"]] = r * np.cos(w * T - lag)
    x[:, IDX["z"]] = 1.02
    m = compute_metrics(trace(states=x, reference=ref), config=cfg({"kind": "circle"}))
    assert_allclose(m.mean_radius_m, r, rtol=1e-12)
    assert_allclose(m.radius_error_pct, -10.0, rtol=1e-10)
    assert_allclose(m.phase_lag_deg, 10.0, rtol=1e-9)
    planar = math.sqrt(R**2 + r**2 - 2 * R * r * math.cos(lag))
    assert_allclose(m.rms_position_error_m, math.hypot(planar, 0.02), rtol=1e-9)
    assert_allclose(m.max_position_error_m, math.hypot(planar, 0.02), rtol=1e-9)
    assert_allclose(m.max_abs_z_error_m, 0.02, rtol=1e-9)
    assert m.final_position_error_m is None and m.settling_time_s is None


def test_circle_leading_drone_has_negative_lag():
    ref = np.column_stack([0.5 * np.sin(3 * T), 0.5 * np.cos(3 * T), np.ones(T.size)])
    x = np.zeros((T.size, 16))
    x[:, IDX["x"]] = 0.5 * np.sin(3 * T + 0.2)
    x[:, IDX["y"]] = 0.5 * np.cos(3 * T + 0.2)
    m = compute_metrics(trace(states=x, reference=ref), config=cfg({"kind": "circle"}))
    assert_allclose(m.phase_lag_deg, -math.degrees(0.2), rtol=1e-9)


def test_window_uses_metrics_from():
    ref = np.ones((T.size, 3))
    x = np.zeros((T.size, 16))
    x[:, [0, 2, 4]] = np.where(T[:, None] >= 8.0, 1.0, 0.0) + np.where(T[:, None] >= 8.0, 0.0, 0.5)
    config = cfg(SETPOINT, metrics_from=8.0)
    m = compute_metrics(trace(states=x, reference=ref), config=config)
    assert_allclose(m.rms_position_error_m, 0.0, atol=1e-15)
    m_all = compute_metrics(trace(states=x, reference=ref), config=cfg(SETPOINT, metrics_from=0.0))
    assert m_all.rms_position_error_m > 0.1


def test_setpoint_settling_and_overshoot():
    x = np.zeros((T.size, 16))
    step = 1.0 - np.exp(-T)
    x[:, IDX["x"]] = step
    x[:, IDX["y"]] = step
    x[:, IDX["z"]] = step + 0.3 * np.sin(np.pi * T / 4) * (T <= 4)   # z overshoots by 0.3 * ... at t = 2
    ref = np.ones((T.size, 3))
    m = compute_metrics(trace(states=x, reference=ref), config=cfg(SETPOINT))
    z_over = np.max(x[:, IDX["z"]] - 1.0) * 100.0
    assert_allclose(m.overshoot_pct, z_over, rtol=1e-12)
    assert 15.0 < m.overshoot_pct < 25.0  # 1 - exp(-t) + 0.3 sin(pi t / 4) peaks near 19.5 %
    err = np.linalg.norm(x[:, [0, 2, 4]] - 1.0, axis=1)
    last_out = T[np.nonzero(err > 0.05 * math.sqrt(3))[0][-1]]
    assert_allclose(m.settling_time_s, last_out, rtol=1e-12)
    assert_allclose(m.final_position_error_m, err[-1], rtol=1e-12)


def test_setpoint_without_overshoot():
    x = np.zeros((T.size, 16))
    x[:, [0, 2, 4]] = (1.0 - np.exp(-2 * T))[:, None]
    m = compute_metrics(trace(states=x, reference=np.ones((T.size, 3))), config=cfg(SETPOINT))
    assert m.overshoot_pct == 0.0
    # error sqrt(3) exp(-2t) > 0.05 sqrt(3)  <=>  t < ln(20)/2
    assert_allclose(m.settling_time_s, math.log(20) / 2, atol=DT)


def test_observer_rms_error():
    x = np.zeros((T.size, 16))
    x[:, IDX["va"]] = np.sin(T)
    est = np.zeros((T.size, 4))
    est[:, 0] = 0.01
    est[:, 1] = np.sin(T) - 0.02
    est[:, 3] = np.where(np.arange(T.size) % 2 == 0, 0.1, -0.1)
    m = compute_metrics(trace(states=x, estimates=est), config=cfg(SETPOINT))
    assert set(m.observer_rms_error) == {"a", "va", "b", "vb"}
    assert_allclose(m.observer_rms_error["a"], 0.01, rtol=1e-12)
    assert_allclose(m.observer_rms_error["va"], 0.02, rtol=1e-9)
    assert_allclose(m.observer_rms_error["b"], 0.0, atol=1e-15)
    assert_allclose(m.observer_rms_error["vb"], 0.1, rtol=1e-12)
    assert "observer_rms_error.va" in m.flat()


def test_run_that_stopped_before_the_window_gives_nan():
    short_t = T[:101]  # stopped at 1 s, window starts at 6.67 s
    res = trace()
    res = SimResult(**{**res.__dict__, "time": short_t, "states": res.states[:101], "inputs": res.inputs[:101],
                       "du": res.du[:101], "reference": res.reference[:101], "measurements": res.measurements[:101],
                       "filter_states": res.filter_states[:101], "status": "pole_dropped", "end_time": 1.0})
    m = compute_metrics(res, config=cfg(SETPOINT))
    assert m.status == "pole_dropped" and m.end_time_s == 1.0
    assert math.isnan(m.rms_position_error_m)
    assert math.isfinite(m.max_abs_roll_deg)


@pytest.mark.parametrize("kind", ["setpoint", "circle"])
def test_metric_names_are_the_contract(kind):
    m = compute_metrics(trace(reference=np.ones((T.size, 3))), config=cfg({"kind": kind}))
    common = {"max_abs_roll_deg", "max_abs_pitch_deg", "max_abs_yaw_deg", "max_tilt_deg", "max_pole_tilt_deg",
              "max_pole_axis_deg", "max_thrust_N", "min_thrust_N", "max_abs_torque_Nm", "control_energy",
              "status", "end_time_s", "rms_position_error_m", "max_position_error_m", "max_abs_z_error_m"}
    extra = ({"mean_radius_m", "radius_error_pct", "phase_lag_deg"} if kind == "circle"
             else {"final_position_error_m", "settling_time_s", "overshoot_pct"})
    assert set(m.as_dict()) == common | extra


def test_settling_time_is_nan_when_never_settled():
    x = np.zeros((T.size, 16))
    x[:, [0, 2, 4]] = (0.5 * T / 10)[:, None]  # halfway at the end
    m = compute_metrics(trace(states=x, reference=np.ones((T.size, 3))), config=cfg(SETPOINT))
    assert math.isnan(m.settling_time_s)


def test_circular_mean_near_half_turn():
    from poledrone.results.metrics import circular_mean_deg

    lags = np.radians(np.r_[np.full(50, 179.0), np.full(50, -179.0)])
    assert_allclose(abs(circular_mean_deg(lags)), 180.0, atol=1e-9)   # an arithmetic mean says 0
    assert_allclose(circular_mean_deg(np.radians([170.0, -160.0])), -175.0, atol=1e-9)
    assert_allclose(circular_mean_deg(np.radians([350.0, 20.0])), 5.0, atol=1e-9)  # unwrapped input
    assert math.isnan(circular_mean_deg(np.array([])))
    assert math.isnan(circular_mean_deg(np.radians([0.0, 180.0])))                # no mean direction


@pytest.mark.parametrize("first, second, expected", [(179.0, -179.0, 180.0), (-178.0, 176.0, 179.0),
                                                     (1.0, -3.0, -1.0)])
def test_circle_phase_lag_is_a_circular_mean(first, second, expected):
    # the drone trails by `first` deg during the first half of the window and by `second` after
    ref = np.column_stack([0.5 * np.sin(3 * T), 0.5 * np.cos(3 * T), np.ones(T.size)])
    lag = np.radians(np.where(T < 8.5, first, second))
    x = np.zeros((T.size, 16))
    x[:, IDX["x"]] = 0.4 * np.sin(3 * T - lag)
    x[:, IDX["y"]] = 0.4 * np.cos(3 * T - lag)
    m = compute_metrics(trace(states=x, reference=ref), config=cfg({"kind": "circle"}, metrics_from=7.0))
    got = m.phase_lag_deg
    assert_allclose(min(abs(got - expected), abs(abs(got - expected) - 360.0)), 0.0, atol=0.05)
    assert_allclose(m.mean_radius_m, 0.4, rtol=1e-9)


def test_a_diverging_run_gives_metrics_without_warnings(recwarn):
    import dataclasses

    from conftest import CONFIGS
    from poledrone.config.loader import load_config
    from poledrone.experiment import run_experiment

    out = run_experiment(load_config(CONFIGS / "circle.yaml", overrides=["simulation.duration=0.5"]), write=False)
    # the last logged steps of a blow-up, folded from the traces (tally=None: a result of traces alone)
    blown = dataclasses.replace(out.result, du=out.result.du * 1e200, tally=None)
    m = compute_metrics(blown, config=out.config)
    assert m.control_energy == float("inf")
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]
