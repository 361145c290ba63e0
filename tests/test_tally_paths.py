"""The integrator without logs folds every row the integrator with logs folds: batches whose lanes
stop at different rows and for different reasons (pole dropped, out of bounds, diverged,
completed) or measure from different instants, with pushes (the impulse code), gusts (a force
that changes every step), rotors, a sampled and delayed controller, an observer, RK4 substeps;
each lane's tally, status, end time and message equal those of the run alone with traces, bit
for bit."""

from __future__ import annotations

import dataclasses

import pytest
from numpy.testing import assert_array_equal

from conftest import CONFIGS, short
from poledrone.config.loader import load_config
from poledrone.control.design import design
from poledrone.results.metrics import compute_metrics
from poledrone.results.runfile import write_run
from poledrone.sim.simulate import prepare, simulate_prepared

PUSHES = ("disturbances.pushes=[{time: 0.3, target: drone, impulse: [0.1, 0.0, 0.0]}, "
          "{time: 0.56, target: drone, impulse: [0.0, 0.05, 0.02]}]")
GUSTS = "disturbances.gusts={std: [0.2, 0.2, 0.1], time_constant: 0.5}"
LEAD = tuple(f"controller.input_weights.{u}.lead.pole_tau=0.0015" for u in ("thrust", "tau_x", "tau_y", "tau_z"))
LANES = {"pole limit": ["simulation.pole_limit_deg=3"], "z bound": ["simulation.bounds={z: [-10.0, 0.5]}"],
         "mass": ["plant.mass=0.55"]}

BATCHES = {  # name -> (configs of the lanes, the statuses they end with)
    "pushes and gusts": ([load_config(CONFIGS / "circle.yaml", overrides=["simulation.duration=1.0", PUSHES, GUSTS,
                                                                          "noise.seed=3", *extra])
                          for extra in ([], *LANES.values(), ["simulation.metrics_from=0.2"])],
                         ["completed", "pole_dropped", "out_of_bounds", "completed", "completed"]),
    "rotors, sample time, delay, wind, pushes": (
        [load_config(CONFIGS / "reality" / "circle_reality.yaml", overrides=["simulation.duration=1.0", PUSHES, *extra])
         for extra in ([], *LANES.values())], ["completed", "completed", "out_of_bounds", "completed"]),
    "diverged beside dropped": ([load_config(CONFIGS / "reality" / "circle_delay_10ms.yaml",
                                             overrides=["simulation.duration=0.6", *extra])
                                 for extra in ([], ["simulation.pole_limit_deg=0.2"], ["plant.mass=0.55"])],
                                ["diverged", "pole_dropped", "diverged"]),
    "set-point, observer, noise, pushes": (
        [load_config(CONFIGS / "observer_slow_noisy.yaml",
                     overrides=["simulation.duration=1.0", "simulation.metrics_from=0.5", PUSHES, *extra])
         for extra in ([], ["simulation.pole_limit_deg=2"], ["plant.mass=0.6"])],
        ["completed", "pole_dropped", "completed"]),
    "substeps and pushes": ([short({"simulation": {"dt": 0.004}}, duration=1.0, overrides=LEAD + (PUSHES, *extra))
                             for extra in ([], ["simulation.pole_limit_deg=1"], ["simulation.bounds={z: [-10.0, 0.5]}"])],
                            ["completed", "pole_dropped", "out_of_bounds"]),
}


@pytest.mark.parametrize("name", list(BATCHES))
def test_a_batch_without_traces_folds_the_rows_of_each_run_alone(name):
    configs, statuses = BATCHES[name]
    runs = [prepare(c, design(c)) for c in configs]
    assert len({r.batch_key for r in runs}) == 1, "the lanes must integrate together"
    bare = simulate_prepared(runs, traces=False)
    alone = [simulate_prepared([r])[0] for r in runs]
    if statuses is not None:
        assert [r.status for r in alone] == statuses, [r.message for r in alone]
    if name == "substeps and pushes":
        assert runs[0].substeps > 1
    for config, b, a in zip(configs, bare, alone):
        assert not b.has_traces
        assert (b.status, b.end_time, b.message) == (a.status, a.end_time, a.message)
        assert b.tally.rows == a.tally.rows == a.time.size
        assert_array_equal(b.tally.sums, a.tally.sums)
        # repr: every float exactly, and NaN equal to NaN
        assert repr(compute_metrics(b, config=config)) == repr(compute_metrics(a, config=config))


def test_a_result_without_traces_is_measured_but_not_written(tmp_path):
    """Only a sweep that keeps no traces integrates without them, and it writes no run file; a
    library caller who asks for one gets a clear error, not a NoneType traceback, and no file."""
    config = short(duration=0.2)
    d = design(config)
    bare, = simulate_prepared([prepare(config, d)], traces=False)
    metrics = compute_metrics(bare, config=config)
    with pytest.raises(ValueError, match="without traces"):
        write_run(tmp_path / "run.h5", config=config, design=d, result=bare, metrics=metrics)
    assert not list(tmp_path.iterdir())
    with pytest.raises(ValueError, match="neither a tally nor traces"):
        compute_metrics(dataclasses.replace(bare, tally=None), config=config)
