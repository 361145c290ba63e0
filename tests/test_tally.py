"""The integrator's tally: the metrics it folds while it runs are the fold of the traces it logs,
and a run without traces has the metrics, status and message of the same run with them."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from conftest import CONFIGS, short
from poledrone.config.loader import load_config
from poledrone.control.design import design
from poledrone.results.metrics import compute_metrics
from poledrone.sim.simulate import prepare, simulate_prepared

CASES = {  # name -> (config, expected status)
    "circle": (load_config(CONFIGS / "circle.yaml", overrides=["simulation.duration=1.0"]), "completed"),
    "setpoint, observer and noise": (load_config(CONFIGS / "observer_slow_noisy.yaml",
                                                 overrides=["simulation.duration=1.0", "simulation.metrics_from=0.5"]), "completed"),
    "rotors, sample time, delay, wind": (load_config(CONFIGS / "reality" / "circle_reality.yaml",
                                                     overrides=["simulation.duration=1.0"]), None),
    "substeps (lead pole 1.5 ms at dt 4 ms)": (short({"simulation": {"dt": 0.004}}, duration=1.0, overrides=tuple(
        f"controller.input_weights.{u}.lead.pole_tau=0.0015" for u in ("thrust", "tau_x", "tau_y", "tau_z"))),
        "completed"),
    "pole dropped": (load_config(CONFIGS / "circle.yaml", overrides=["simulation.duration=3",
                                                                     "simulation.pole_limit_deg=2"]), "pole_dropped"),
    "out of bounds": (short({"design_plant": {"mass": 0.5}, "plant": {"mass": 8.0},
                             "simulation": {"bounds": {"z": [-0.05, 5.0]}}}, duration=1.0), "out_of_bounds"),
    "diverged (10 ms latency)": (load_config(CONFIGS / "reality" / "circle_delay_10ms.yaml",
                                             overrides=["simulation.duration=0.5"]), "diverged"),
}


def _equal(a: dict, b: dict, *, rtol: float) -> None:
    assert a.keys() == b.keys()
    for key, value in a.items():
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(b[key]), key
        elif isinstance(value, float):
            assert_allclose(b[key], value, rtol=rtol, atol=0.0, err_msg=key)
        else:
            assert b[key] == value, key


@pytest.fixture(scope="module", params=list(CASES), ids=list(CASES))
def case(request):
    config, expected = CASES[request.param]
    run = prepare(config, design(config))
    traced, = simulate_prepared([run])
    bare, = simulate_prepared([run], traces=False)
    if expected is not None:
        assert traced.status == expected, traced.message
    return config, traced, bare


def test_the_tally_is_the_fold_of_the_logged_traces(case):
    """Folded in the integrator or afterwards from the logs, the metrics are the same bit for bit:
    one function folds the same values.  (The integrator's reference instant of row k is
    2 k n (h / 2), the log's k dt: equal here, with 1 or 2 substeps; with 3 they could differ by
    rounding, not by the definition.)"""
    config, traced, _ = case
    online = compute_metrics(traced, config=config).flat()
    folded = compute_metrics(dataclasses.replace(traced, tally=None), config=config).flat()
    _equal(online, folded, rtol=0.0)
    assert traced.tally.rows == traced.time.size


def test_a_run_without_traces_measures_as_the_run_with_them(case):
    """The unlogged integrator does the same arithmetic: the same metrics bit for bit, status,
    end time and message (the states out of bounds named from the integrator's record), and no
    per-row arrays."""
    config, traced, bare = case
    assert not bare.has_traces and traced.has_traces
    assert bare.states is None and bare.time is None and bare.du is None
    assert (bare.status, bare.end_time, bare.message) == (traced.status, traced.end_time, traced.message)
    _equal(compute_metrics(traced, config=config).flat(), compute_metrics(bare, config=config).flat(), rtol=0.0)
    assert_allclose(bare.tally.sums, traced.tally.sums, rtol=0, atol=0)


def test_the_states_out_of_bounds_are_named():
    config, _ = CASES["out of bounds"]
    bare, = simulate_prepared([prepare(config, design(config))], traces=False)
    assert "left simulation.bounds (z)" in bare.message


def test_a_nan_in_a_trace_makes_its_peak_nan_as_numpy_max_does():
    """The tally's extremes follow numpy's max: one NaN row makes the peak NaN (not skipped)."""
    config, _ = CASES["circle"]
    run = prepare(config, design(config))
    traced, = simulate_prepared([run])
    states = traced.states.copy()
    states[5, 6] = np.nan  # roll at row 5
    m = compute_metrics(dataclasses.replace(traced, states=states, tally=None), config=config)
    assert math.isnan(m.max_abs_roll_deg) and math.isnan(m.max_tilt_deg)
    assert not math.isnan(m.max_abs_pitch_deg)
