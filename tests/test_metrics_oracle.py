"""The metrics of the integrator's tally against the numpy metrics they replaced (tests/_old_metrics.py,
the function of 2139a79): on synthetic traces built to hit the edge cases (NaN and inf rows, no
row, one row, a window never reached, zero vectors on the circle, set-points already reached or
never settled) and on short runs of every shipped config.  Sums may differ in the last bits (numpy
sums pairwise, the tally in row order); every NaN, every branch, every extreme must be the same."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from _old_metrics import old_compute_metrics
from conftest import CONFIGS
from poledrone.config.loader import config_from_dict, load_config
from poledrone.control.design import design
from poledrone.model.names import IDX
from poledrone.results.metrics import compute_metrics
from poledrone.sim.simulate import SimResult, prepare, simulate_prepared

DT = 0.01
RTOL = 1e-10  # sums in another order; extremes, NaNs and branches exactly


def _same(new: dict, old: dict, *, rtol: float = RTOL) -> None:
    assert new.keys() == old.keys()
    for key, want in old.items():
        got = new[key]
        if isinstance(want, float):
            assert isinstance(got, float), key
            if math.isnan(want):
                assert math.isnan(got), f"{key}: {got} (numpy: NaN)"
            elif math.isinf(want) or want == 0.0:
                assert got == want, f"{key}: {got} (numpy: {want})"
            else:
                assert_allclose(got, want, rtol=rtol, atol=0.0, err_msg=key)
        else:
            assert got == want, key


def _check(result: SimResult, config) -> dict:
    """The new metrics of a result of traces alone equal the old ones; returns them."""
    assert result.tally is None
    new = compute_metrics(result, config=config).flat()
    with np.errstate(all="ignore"):
        old = old_compute_metrics(result, config=config).flat()
    _same(new, old)
    return new


def _result(n: int, *, seed: int = 0, estimates: bool = False, rotors: bool = False, disturbed: bool = False,
            edit=None) -> SimResult:
    """A random trace of n rows (dt 10 ms) with the optional blocks; ``edit(arrays)`` changes the arrays."""
    rng = np.random.default_rng(seed)
    arrays = dict(
        time=np.arange(n) * DT,
        states=0.05 * rng.standard_normal((n, 16)),
        du=0.1 * rng.standard_normal((n, 4)),
        reference=0.5 * rng.standard_normal((n, 3)),
        estimates=0.05 * rng.standard_normal((n, 4)) if estimates else None,
        rotor_thrust=rng.uniform(0.0, 5.0, (n, 4)) if rotors else None,
        rotor_command=rng.uniform(-1.0, 6.0, (n, 4)) if rotors else None,
        disturbance_force=rng.standard_normal((n, 3)) if disturbed else np.zeros((n, 3)),
    )
    arrays["states"][:, IDX["x"]] += 0.5  # off the circle's centre
    if edit is not None:
        edit(arrays)
    arrays["inputs"] = arrays.pop("inputs", arrays["du"] + np.array([4.905, 0.0, 0.0, 0.0]))
    return SimResult(measurements=arrays["states"], filter_states=np.zeros((n, 0)), filter_names=(),
                     status="completed", end_time=float(arrays["time"][-1]) if n else 0.0, message="",
                     substeps=1, step=DT, fastest_mode=1.0, rotor_bounds=(0.0, 5.0) if rotors else None,
                     disturbed=disturbed, **arrays)


def _config(kind: str, *, duration: float = 10.0, window: float | None = None, position=(1.0, 1.0, 1.0),
            center=(0.0, 0.0)):
    reference = ({"kind": "circle", "radius": 0.5, "center": list(center)} if kind == "circle"
                 else {"kind": "setpoint", "position": list(position)})
    sim = {"duration": duration, "dt": DT}
    if window is not None:
        sim["metrics_from"] = window
    return config_from_dict({"reference": reference, "simulation": sim})


KINDS = ("circle", "setpoint")
FULL = dict(estimates=True, rotors=True, disturbed=True)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("n", [0, 1, 2, 7, 1001])
def test_random_traces_of_any_length(kind, n):
    """No row (every metric NaN but the energy, 0), one row (no interval: energy 0), a few, many;
    the window from 2/3 of 10 s: rows 667.. of 1001, never reached by the shorter traces."""
    m = _check(_result(n, seed=n, **FULL), _config(kind))
    assert (math.isnan(m["rms_position_error_m"])) == (n < 668)
    assert (math.isnan(m["max_abs_roll_deg"])) == (n == 0)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("window", [0.0, 0.03, 0.035, 0.06, 0.07])
def test_window_edges(kind, window):
    """7 rows (0 .. 60 ms): a window from a row, between rows, at the last row, after it."""
    m = _check(_result(7, seed=3, **FULL), _config(kind, duration=1.0, window=window))
    assert math.isnan(m["rms_position_error_m"]) == (window > 0.06)


@pytest.mark.parametrize("kind", KINDS)
def test_uneven_instants(kind):
    """A result built by hand may log at uneven instants: the energy's trapezoids and the window
    follow its own times."""
    def edit(arrays):
        arrays["time"] = np.cumsum(np.random.default_rng(8).uniform(0.0, 2 * DT, arrays["time"].size))
    _check(_result(1001, seed=8, edit=edit, **FULL), _config(kind))


def _nan_at(name: str, column: int, row: int):
    def edit(arrays):
        arrays[name] = arrays[name].copy()
        arrays[name][row, column] = np.nan
    return edit


NAN_CELLS = [("states", IDX[s]) for s in ("x", "y", "z", "roll", "pitch", "yaw", "a", "b", "va", "vb")] + [
    ("du", 0), ("du", 2), ("reference", 0), ("reference", 2), ("estimates", 1), ("rotor_thrust", 3),
    ("rotor_command", 0), ("disturbance_force", 1)]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("row", [0, 2, 699, 1000])
@pytest.mark.parametrize("cell", NAN_CELLS, ids=[f"{a}[{c}]" for a, c in NAN_CELLS])
def test_a_nan_anywhere(kind, row, cell):
    """A NaN in any series a metric reads, before the window, in it, in the last row: numpy's max
    and min make an extreme NaN; a comparison with NaN is false (settling, saturation)."""
    _check(_result(1001, seed=row, edit=_nan_at(*cell, row), **FULL), _config(kind))


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("value", [np.inf, -np.inf, 1e200])
def test_infinite_and_huge_inputs(kind, value):
    """A blow-up's last rows: an infinite or overflowing du makes the energy inf, a torque peak inf."""
    def edit(arrays):
        arrays["du"][-3:, 1] = value
        arrays["inputs"] = arrays["du"] + 4.905
    _check(_result(1001, seed=1, edit=edit, **FULL), _config(kind))


def test_circle_zero_vectors():
    """The drone at the centre (no direction: angle 0, as atan2(+0, +0)) and the reference at the
    centre, in some rows of the window or in all of them (mean vector zero: phase lag NaN)."""
    config = _config("circle", center=(0.2, -0.1))

    def some(arrays):
        arrays["states"][700:750, [IDX["x"], IDX["y"]]] = [0.2, -0.1]
        arrays["reference"][720:800, :2] = [0.2, -0.1]
    m = _check(_result(1001, seed=5, edit=some), config)
    assert not math.isnan(m["phase_lag_deg"])

    def drone_at_centre(arrays):
        arrays["states"][:, [IDX["x"], IDX["y"]]] = [0.2, -0.1]
        arrays["reference"][:, :2] = [0.2, -0.1]
    m = _check(_result(1001, seed=5, edit=drone_at_centre), config)
    assert m["mean_radius_m"] == 0.0 and m["phase_lag_deg"] == 0.0  # both (1, 0): no lag

    def opposite(arrays):  # half the window lags +90 deg, half -90 deg: the mean vector vanishes
        t = arrays["time"]
        arrays["reference"][:, 0], arrays["reference"][:, 1] = np.sin(t), np.cos(t)
        sign = np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)
        arrays["states"][:, IDX["x"]], arrays["states"][:, IDX["y"]] = sign * np.cos(t), -sign * np.sin(t)
    m = _check(_result(1000, seed=5, edit=opposite), _config("circle", duration=9.99))
    assert math.isnan(m["phase_lag_deg"])


@pytest.mark.parametrize("scale", [1e160, 1e-170, 1e-300])
def test_circle_radius_of_huge_and_tiny_offsets(scale):
    """A diverging run without x, y bounds logs offsets whose squares overflow (1e160 m) or
    underflow (1e-170 m): the radius and the drone's direction are numpy's hypot, not inf or 0."""
    def edit(arrays):
        arrays["states"][900:, IDX["x"]] = 0.6 * scale
        arrays["states"][900:, IDX["y"]] = -0.8 * scale
    m = _check(_result(1001, seed=6, edit=edit), _config("circle"))
    assert math.isfinite(m["mean_radius_m"]) and math.isfinite(m["phase_lag_deg"])


@pytest.mark.parametrize("case", ["settles", "never", "last row outside", "at target", "already there",
                                  "one axis", "nan start"])
def test_setpoint_settling_and_overshoot(case):
    """Settling: the last row outside 5 % of the initial distance (none: 0 s; the last row: never,
    NaN); overshoot over the axes with a step (none: 0 %)."""
    target = np.array([1.0, -0.5, 1.0])
    start = {"one axis": np.array([1.0, 0.0, 1.0]), "already there": target}.get(case, np.zeros(3))

    def edit(arrays):
        t = arrays["time"][:, None]
        path = target + (start - target) * np.exp(-t) * np.cos(2.0 * t)  # overshoots, then settles
        if case == "never":
            path = start + (target - start) * 0.5 * np.minimum(t, 1.0)
        if case == "last row outside":
            path[-1] = start
        if case in ("at target", "already there"):
            path[:] = target
            if case == "at target":
                path[0] = 0.0
        if case == "nan start":
            path[0, 1] = np.nan
        arrays["states"][:, [IDX["x"], IDX["y"], IDX["z"]]] = path
        arrays["reference"][:] = target
    m = _check(_result(1001, seed=2, edit=edit, estimates=True), _config("setpoint", position=tuple(target)))
    if case in ("never", "last row outside"):
        assert math.isnan(m["settling_time_s"])
    if case == "already there":
        assert m["settling_time_s"] == 0.0 and m["overshoot_pct"] == 0.0
    if case == "settles":
        assert 0.0 < m["settling_time_s"] < 10.0 and m["overshoot_pct"] > 0.0


def test_rotor_commands_exactly_at_the_bounds_count_as_saturated():
    def edit(arrays):
        arrays["rotor_command"][:] = 2.0
        arrays["rotor_command"][::4, 1] = 0.0   # at f_min
        arrays["rotor_command"][1::4, 2] = 5.0  # at f_max
    m = _check(_result(1000, seed=4, edit=edit, rotors=True), _config("circle", duration=9.99))
    assert m["saturation_fraction"] == 0.5


# --------------------------------------------------------------------------- real runs
REAL = sorted(CONFIGS.glob("*.yaml")) + sorted((CONFIGS / "reality").glob("*.yaml"))
EXTRA = {"circle_push": ["disturbances.pushes=[{time: 0.6, target: drone, impulse: [0.1, 0.0, 0.0]}]"]}  # the push inside the short run


@pytest.mark.parametrize("path", REAL, ids=[p.stem for p in REAL])
def test_the_shipped_configs_measure_as_numpy_measured_their_traces(path):
    """1.2 s of each config (window from 0.4 s): the kernel's tally and the tally of a run without
    traces against numpy's metrics of the logged traces."""
    config = load_config(path, overrides=["simulation.duration=1.2", "simulation.metrics_from=0.4",
                                           *EXTRA.get(path.stem, [])])
    run = prepare(config, design(config))
    traced, = simulate_prepared([run])
    bare, = simulate_prepared([run], traces=False)
    with np.errstate(all="ignore"):
        old = old_compute_metrics(traced, config=config).flat()
    _same(compute_metrics(traced, config=config).flat(), old)
    _same(compute_metrics(bare, config=config).flat(), old)
    _same(compute_metrics(dataclasses.replace(traced, tally=None), config=config).flat(), old)
