"""Monte Carlo sweeps: seeded random axes, the success-rate/percentile summary, histograms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from typer.testing import CliRunner

from conftest import CONFIGS, short
from poledrone.cli import app
from poledrone.config.loader import ConfigError, load_config
from poledrone.sweep.engine import SweepOptions, plan_sweep, run_sweep
from poledrone.sweep.grid import make_axes, parse_values
from poledrone.sweep.summary import read_summary, summarize, wilson_interval

runner = CliRunner()


class Quiet:
    def start(self, *, name, total, skipped):
        pass

    def done(self, rows):
        pass

    def stop(self):
        pass


def test_same_seed_same_values_other_seed_others():
    a = make_axes({}, extra=["plant.mass=uniform(0.4, 0.6, 50)"], seed=7)[0]
    b = make_axes({}, extra=["plant.mass=uniform(0.4, 0.6, 50)"], seed=7)[0]
    c = make_axes({}, extra=["plant.mass=uniform(0.4, 0.6, 50)"], seed=8)[0]
    assert a.values == b.values and a.drawn
    assert a.values != c.values
    assert min(a.values) >= 0.4 and max(a.values) < 0.6
    # the draw is numpy's: the same generator gives the same numbers
    assert_allclose(a.values, np.random.default_rng(7).uniform(0.4, 0.6, 50), rtol=0, atol=0)


def test_list_axes_are_not_drawn():
    axis = make_axes({"plant.mass": [0.5, 0.6]}, extra=["plant.gravity=linspace(9, 10, 3)"])
    assert not any(a.drawn for a in axis)


def test_axes_draw_in_order_from_one_generator():
    two = make_axes({"plant.mass": "normal(0.5, 0.01, 4)"}, extra=["plant.gravity=normal(9.81, 0.1, 4)"], seed=1)
    rng = np.random.default_rng(1)
    assert_allclose(two[0].values, rng.normal(0.5, 0.01, 4), rtol=0, atol=0)
    assert_allclose(two[1].values, rng.normal(9.81, 0.1, 4), rtol=0, atol=0)


def test_distributions_have_their_moments():
    rng = np.random.default_rng(0)
    n = 20000
    normal = np.array(parse_values(f"normal(2, 0.5, {n})", rng=rng))
    assert_allclose([normal.mean(), normal.std()], [2.0, 0.5], rtol=0.02)
    logn = np.array(parse_values(f"lognormal(0.5, 0.2, {n})", rng=rng))
    assert_allclose(np.median(logn), 0.5, rtol=0.01)
    assert_allclose(np.log(logn).std(), 0.2, rtol=0.02)
    trunc = np.array(parse_values(f"truncnormal(0, 1, -0.5, 2, {n})", rng=rng))
    assert trunc.min() >= -0.5 and trunc.max() <= 2.0
    # mean of the standard normal truncated to [-0.5, 2]: (phi(a) - phi(b)) / (Phi(b) - Phi(a))
    phi = lambda x: math.exp(-x * x / 2) / math.sqrt(2 * math.pi)
    Phi = lambda x: 0.5 * (1 + math.erf(x / math.sqrt(2)))
    expected = (phi(-0.5) - phi(2.0)) / (Phi(2.0) - Phi(-0.5))
    assert_allclose(trunc.mean(), expected, atol=0.02)


@pytest.mark.parametrize("text, message", [
    ("uniform(1, 0, 5)", "needs low < high"),
    ("uniform(0, 1)", "takes 3 numbers"),
    ("normal(0, -1, 5)", "std must be >= 0"),
    ("lognormal(-1, 0.1, 5)", "median > 0"),
    ("truncnormal(0, 1, 50, 60, 5)", "holds no probability"),  # beyond double precision: Phi(-50) = 0
    ("normal(0, 1, 2.5)", "positive integer"),
    ("uniform(0, nan, 3)", "finite numbers"),
])
def test_bad_random_forms_are_config_errors(text, message):
    with pytest.raises(ConfigError) as err:
        parse_values(text, where=f"--grid plant.mass={text}", rng=np.random.default_rng(0))
    assert message in err.value.problems[0]
    assert err.value.problems[0].startswith(f"--grid plant.mass={text}")


def test_wilson_interval_known_values():
    from scipy.special import ndtri

    # the quantile from the standard library is scipy's to rounding; an interval to 1e-15
    z = float(ndtri(0.975))
    p, n = 0.8, 10
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    assert_allclose(wilson_interval(8, 10), (centre - half, centre + half), rtol=1e-15)
    assert_allclose(wilson_interval(8, 10), (0.4902, 0.9433), atol=1e-4)
    assert_allclose(wilson_interval(0, 20), (0.0, 0.1611), atol=1e-4)
    assert_allclose(wilson_interval(20, 20), (0.8389, 1.0), atol=1e-4)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def test_summary_percentiles_over_completed_points_only():
    rows = [{"id": str(i), "status": "completed", "m": str(float(i))} for i in range(101)]
    rows.append({"id": "x", "status": "pole_dropped", "m": "1000"})
    s = summarize(rows, metrics=("m",))
    assert (s.total, s.completed) == (102, 101)
    q = s.quantities[1]
    assert q.name == "m" and q.n == 101
    assert_allclose([q.low, q.estimate, q.high], [5.0, 50.0, 95.0], rtol=0, atol=1e-12)
    assert_allclose(s.success.estimate, 101 / 102)


def test_monte_carlo_sweep_writes_a_summary_and_resumes(tmp_path):
    config = short(duration=0.3)
    grid = ("plant.mass=uniform(0.45, 0.55, 4)", "noise.seed=0,1")
    options = SweepOptions(grid=grid, out=tmp_path, workers=1, seed=3)
    first = run_sweep(config, options=options, reporter=Quiet())
    assert first.plan.monte_carlo and len(first.rows) == 8 and first.ran == 8
    summary = read_summary(tmp_path / "summary.csv")
    assert summary.total == 8 and summary.completed == 8
    assert_allclose(summary.success.estimate, 1.0)
    again = run_sweep(config, options=options, reporter=Quiet())
    assert again.ran == 0 and again.skipped == 8  # same seed: same ids, nothing to run
    other = plan_sweep(config, grid=grid, seed=4)
    assert {p.id for p in other.points}.isdisjoint({r["id"] for r in first.rows})


def test_seed_from_the_sweep_section_and_zip_with_a_list(tmp_path):
    config = short(duration=0.1)
    data = config.model_dump(mode="json")
    data["sweep"] = {"grid": {"plant.mass": "uniform(0.45, 0.55, 3)", "noise.seed": [0, 1, 2]}, "zip": True, "seed": 5}
    from poledrone.config.schema import ExperimentConfig

    plan = plan_sweep(ExperimentConfig.model_validate(data))
    assert len(plan.points) == 3 and plan.seed == 5
    masses = [dict(p.values)["plant.mass"] for p in plan.points]
    assert_allclose(masses, np.random.default_rng(5).uniform(0.45, 0.55, 3), rtol=0, atol=0)


def test_cli_monte_carlo_and_histogram(tmp_path):
    out = tmp_path / "mc"
    result = runner.invoke(app, ["sweep", str(CONFIGS / "circle.yaml"), "--grid", "plant.mass=normal(0.5, 0.02, 3)",
                                 "--set", "simulation.duration=0.2", "--out", str(out), "--workers", "1",
                                 "--seed", "2"])
    assert result.exit_code == 0, result.output
    assert "success rate: 3/3 completed" in result.output
    assert (out / "summary.csv").is_file()
    result = runner.invoke(app, ["plot", str(out), "--hist", "--out", str(tmp_path / "figs")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "figs" / "mc_histograms.png").is_file()
    bad = runner.invoke(app, ["sweep", str(CONFIGS / "circle.yaml"), "--grid", "plant.mass=uniform(1, 0, 3)",
                              "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 2 and "needs low < high" in bad.output


def test_histogram_marks_the_percentiles(tmp_path):
    from poledrone.plot.histogram import histogram_figures

    config = short(duration=0.2)
    run_sweep(config, options=SweepOptions(grid=("plant.mass=uniform(0.45, 0.55, 3)",), out=tmp_path, workers=1),
              reporter=Quiet())
    fig = histogram_figures(tmp_path, metrics=("rms_position_error_m",))["histograms"]
    summary = read_summary(tmp_path / "summary.csv")
    q = {x.name: x for x in summary.quantities}["rms_position_error_m"]
    lines = {l.get_gid(): l.get_xdata()[0] for l in fig.axes[0].lines}
    assert_allclose([lines["p5"], lines["p50"], lines["p95"]], [q.low, q.estimate, q.high], rtol=1e-12)


def test_histogram_of_an_extended_folder_draws_marks_and_counts_from_the_same_points(tmp_path):
    # a second Monte Carlo sweep (another seed) into the folder: metrics.csv holds both, summary.csv
    # the second's; the histogram binned all 5 points under the marks and title of the last 2
    from poledrone.plot.histogram import histogram_figures
    from poledrone.results.table import read_rows

    config = short(duration=0.2)
    for n, seed in ((3, 1), (2, 2)):
        run_sweep(config, options=SweepOptions(grid=(f"plant.mass=uniform(0.45, 0.55, {n})",), out=tmp_path,
                                               workers=1, seed=seed), reporter=Quiet())
    assert read_summary(tmp_path / "summary.csv").total == 2
    _, rows = read_rows(tmp_path / "metrics.csv")
    values = np.array([float(r["rms_position_error_m"]) for r in rows])
    assert values.size == 5
    fig = histogram_figures(tmp_path, metrics=("rms_position_error_m",))["histograms"]
    ax = fig.axes[0]
    assert sum(p.get_height() for p in ax.patches) == 5
    lines = {l.get_gid(): l.get_xdata()[0] for l in ax.lines}
    assert_allclose([lines["p5"], lines["p50"], lines["p95"]], np.percentile(values, [5, 50, 95]), rtol=1e-12)
    assert "5 of 5 completed" in fig.get_suptitle()


def test_histogram_needs_a_monte_carlo_sweep(tmp_path):
    from poledrone.plot.figures import PlotError
    from poledrone.plot.histogram import histogram_figures

    config = short(duration=0.1)
    run_sweep(config, options=SweepOptions(grid=("plant.mass=0.5,0.55",), out=tmp_path, workers=1), reporter=Quiet())
    assert not (tmp_path / "summary.csv").exists()
    with pytest.raises(PlotError, match="no summary.csv"):
        histogram_figures(tmp_path)


def test_points_that_differ_only_in_the_flown_plant_share_one_design(monkeypatch, tmp_path):
    import poledrone.control.design as design_module
    from poledrone.sweep.batch import design_key

    calls = []
    real = design_module.design
    monkeypatch.setattr(design_module, "design", lambda config, **kw: calls.append(1) or real(config, **kw))
    config = short({"design_plant": {"mass": 0.5}}, duration=0.1)
    out = run_sweep(config, options=SweepOptions(grid=("plant.mass=uniform(0.45, 0.55, 6)",), out=tmp_path, workers=1,
                                                 batch_size=6), reporter=Quiet())
    assert len(out.rows) == 6 and len(calls) == 1
    heavier = short({"design_plant": {"mass": 0.6}}, duration=0.1)
    assert design_key(config) != design_key(heavier)
    assert design_key(config) == design_key(short({"design_plant": {"mass": 0.5}, "plant": {"mass": 0.7}}, duration=0.1))


def test_rotor_and_disturbance_metrics_have_columns(tmp_path):
    from poledrone.results.table import read_rows

    config = short({"actuators": {"kind": "rotors", "time_constant": 0.005},
                    "disturbances": {"wind": {"force": [0.2, 0.0, 0.0]}}}, duration=0.2)
    out = run_sweep(config, options=SweepOptions(grid=("plant.mass=0.5,0.55",), out=tmp_path, workers=1),
                    reporter=Quiet())
    header, rows = read_rows(tmp_path / "metrics.csv")
    for name in ("max_rotor_thrust_N", "saturation_fraction", "max_disturbance_force_N"):
        assert name in header
    assert len(out.rows) == 2 and all(float(r["max_disturbance_force_N"]) == pytest.approx(0.2) for r in rows)


def test_truncnormal_far_in_either_tail():
    for window in ((7.5, 8.0), (-10.0, -9.0)):
        values = np.array(parse_values(f"truncnormal(0, 1, {window[0]}, {window[1]}, 2000)", rng=np.random.default_rng(3)))
        assert values.min() >= window[0] and values.max() <= window[1]
        # far in a tail the truncated normal hugs the bound nearest the mean (an exponential of rate ~|bound|)
        near = window[0] if window[0] > 0 else window[1]
        assert abs(values.mean() - near) < 1.5 / abs(near)  # a uniform draw would be 0.25 and 0.5 off
