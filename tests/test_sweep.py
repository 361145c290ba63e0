"""Sweeps: grid forms, product/zip, validated and hashed points, the batched path against
single runs, the table (append, resume, cut-off lines), Ctrl-C, traces, the CLI, the local
pool and a Dask cluster.  Durations are short to keep the suite fast."""

from __future__ import annotations

import collections
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from conftest import CONFIGS, short
from poledrone.cli import app
from poledrone.control.design import design
from poledrone.experiment import run_experiment
from poledrone.sweep.grid import MAX_POINTS, MAX_VALUES, Axis, config_id, expand, make_axes, parse_grid_option, parse_values
from poledrone.config.loader import ConfigError, load_config
from poledrone.sweep.progress import LineReporter
from poledrone.sim.simulate import fastest_mode, loop_matrices, substeps_for
from poledrone.sweep.engine import SweepError, SweepInterrupted, SweepOptions, merged_grid, plan_sweep, run_sweep
from poledrone.results.table import applicable_metrics, read_rows

runner = CliRunner()
GAIN_X = "controller.state_weights.x.resonator.gain"
GAIN_Y = "controller.state_weights.y.resonator.gain"


class Quiet:
    """A reporter that prints nothing; optionally interrupts after ``stop_after`` points."""

    def __init__(self, stop_after: int | None = None):
        self.stop_after, self.n = stop_after, 0

    def start(self, *, name, total, skipped):
        self.total, self.skipped = total, skipped

    def done(self, rows):
        self.n += len(rows)
        if self.stop_after is not None and self.n >= self.stop_after:
            raise KeyboardInterrupt

    def stop(self):
        pass


def sweep(config, out, *, reporter=None, **kw):
    kw.setdefault("workers", 1)
    kw["zip"] = kw.pop("zip_", False)
    return run_sweep(config, options=SweepOptions(out=out, **kw), reporter=reporter or Quiet())


def table(out: Path) -> dict[str, dict[str, str]]:
    header, rows = read_rows(out / "metrics.csv")
    return {r["id"]: r for r in rows}


def invoke(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output
    return result


# --------------------------------------------------------------------------- grid forms
@pytest.mark.parametrize("text, values", [
    ("1,2,3", [1, 2, 3]),
    ("0.5", [0.5]),
    ("1e-3, 2.5e-3", [1e-3, 2.5e-3]),
    ("[-1,-2,-5,-12],[-10,-20,-50,-120]", [[-1, -2, -5, -12], [-10, -20, -50, -120]]),
    ("state, observer", ["state", "observer"]),
    ("linspace(0, 1, 5)", [0.0, 0.25, 0.5, 0.75, 1.0]),
    ("linspace(100, 1600, 16)", [100 * k for k in range(1, 17)]),  # integer arguments, integral values: ints
    ("linspace(1, 3, 3)", [1, 2, 3]),
    ("linspace(5, 5, 1)", [5]),
    ("linspace(0, 10, 4)", [0.0, 3.33333333333, 6.66666666667, 10.0]),
    ("linspace(0.5, 2.5, 3)", [0.5, 1.5, 2.5]),
    ("logspace(0, 2, 3)", [1.0, 10.0, 100.0]),
    ("range(1, 4)", [1, 2, 3]),
    ("range(3)", [0, 1, 2]),
    ("range(10, 0, -4)", [10, 6, 2]),
    ("range(0, 1, 0.25)", [0.0, 0.25, 0.5, 0.75]),
    ("range(0.1, 0.4, 0.1)", [0.1, 0.2, 0.3]),
])
def test_value_forms(text, values):
    got = parse_values(text)
    assert got == values
    assert all(type(g) is type(v) for g, v in zip(got, values))


@pytest.mark.parametrize("text, words", [
    ("linspace(0, 1)", "expected 3"),
    ("linspace(0, 1, 2.5)", "positive integer"),
    ("logspace(a, b, 3)", "numbers"),
    ("range(0, 1, 0)", "nonzero"),
    ("range(1, 0)", "no values"),
    ("", "no values"),
    ("[1, 2", "YAML"),
    # non-finite arguments or values
    ("range(0, inf, 1)", "finite"),
    ("range(-inf, 0)", "finite"),
    ("linspace(0, nan, 3)", "finite"),
    ("linspace(0, 1, inf)", "finite"),
    ("logspace(0, 400, 3)", "not finite"),
    # more values than a path may have: refused before anything is built
    (f"linspace(0, 1, {MAX_VALUES + 1})", f"more than the {MAX_VALUES} allowed"),
    ("linspace(0.1, 1, 1e6)", "1000000 values, more than"),
    ("logspace(0, 1, 1e300)", "allowed per path"),
    ("range(0, 1, 9e-6)", "111112 values, more than"),
    ("range(0, 1, 1e-9)", "1000000000 values, more than"),
    ("range(0, 1e300, 1e-300)", "more values than the 100000 allowed per path"),
])
def test_bad_value_forms(text, words):
    with pytest.raises(ConfigError) as err:
        parse_values(text, where=f"--grid plant.mass={text}")
    assert words in err.value.problems[0] and err.value.problems[0].startswith("--grid plant.mass=")


def test_integral_linspace_and_range_values_are_ints_for_integer_keys():
    plan = plan_sweep(short(duration=0.2), grid=["noise.seed=linspace(1, 3, 3)"])
    assert [p.config.noise.seed for p in plan.points] == [1, 2, 3]
    assert [dict(p.values)["noise.seed"] for p in plan.points] == [1, 2, 3]
    assert plan_sweep(short(duration=0.2), grid=["noise.seed=range(1, 3)"]).points[1].config.noise.seed == 2
    assert parse_values("range(0, 30000000000000000001, 10000000000000000000)")[-1] == 20000000000000000000  # exact


def test_grid_sizes_are_capped_before_expanding(monkeypatch):
    axes = (Axis(path=("plant", "mass"), values=tuple(range(400))),
            Axis(path=("plant", "pole_length"), values=tuple(range(400))))
    with pytest.raises(ConfigError) as err:
        expand(axes)  # 160000 points
    assert err.value.problems == [f"sweep: the grid has 160000 points (400 x 400), more than the {MAX_POINTS} allowed"]
    assert len(expand(axes, zip_=True)) == 400
    with pytest.raises(ConfigError) as err:
        make_axes({"plant.mass": list(range(MAX_VALUES + 1))})
    assert "sweep.grid.plant.mass" in err.value.problems[0] and "more than" in err.value.problems[0]
    r = invoke("sweep", CONFIGS / "circle.yaml", "--grid", "plant.mass=linspace(0.1,1,1e6)", "--workers", "1")
    assert r.exit_code == 2 and r.stderr.count("\n") == 1 and "more than the 100000 allowed" in r.stderr
    monkeypatch.setattr("poledrone.sweep.grid.MAX_VALUES", 3)  # a comma list (a long YAML list is slow to parse)
    with pytest.raises(ConfigError) as err:
        parse_values("1,2,3,4", where="--grid plant.mass=1,2,3,4")
    assert err.value.problems == ["--grid plant.mass=1,2,3,4: 4 values, more than the 3 allowed per path"]


@pytest.mark.parametrize("option", ["name=a,b", "name.x=1", "sweep.zip=true", "sweep=1"])
def test_name_and_sweep_cannot_be_swept(option):
    with pytest.raises(ConfigError) as err:
        parse_grid_option(option)
    assert err.value.problems[0].startswith(f"--grid {option}: ") and "cannot be swept" in err.value.problems[0]
    with pytest.raises(ConfigError) as err:
        make_axes({option.split("=")[0]: [1, 2]})
    assert "cannot be swept" in err.value.problems[0]
    assert parse_grid_option("plant.name_like=1") == ("plant.name_like", [1])  # only the top-level keys


def test_product_expansion_first_path_slowest():
    plan = plan_sweep(short(), grid=["plant.mass=0.5,0.6", "plant.pole_length=0.8,1.0,1.2"])
    assert [dict(p.values) for p in plan.points] == [
        {"plant.mass": m, "plant.pole_length": L} for m in (0.5, 0.6) for L in (0.8, 1.0, 1.2)]
    assert [(p.config.plant.mass, p.config.plant.pole_length) for p in plan.points] == [
        (m, L) for m in (0.5, 0.6) for L in (0.8, 1.0, 1.2)]
    assert len({p.id for p in plan.points}) == 6
    assert plan.header[:3] == ("id", "plant.mass", "plant.pole_length") and plan.header[-2:] == ("status", "error")


def test_zip_expansion_pairs_values_and_needs_equal_lengths():
    plan = plan_sweep(short(), grid=[f"{GAIN_X}=range(100, 400, 100)", f"{GAIN_Y}=linspace(100, 300, 3)"], zip_=True)
    assert [(p.config.controller.state_weights["x"].resonator.gain,
             p.config.controller.state_weights["y"].resonator.gain) for p in plan.points] == [
        (100.0, 100.0), (200.0, 200.0), (300.0, 300.0)]
    with pytest.raises(ConfigError) as err:
        plan_sweep(short(), grid=["plant.mass=0.5,0.6", "plant.pole_length=0.8,1.0,1.2"], zip_=True)
    assert "--zip" in err.value.problems[0] and "plant.mass: 2" in err.value.problems[0]


def test_sweep_section_is_the_grid_and_grid_options_win(tmp_path):
    cfg = tmp_path / "s.yaml"
    cfg.write_text("simulation: {duration: 0.5}\n"
                   "sweep:\n  zip: true\n  grid:\n    plant.mass: [0.5, 0.6]\n    plant.pole_length: range(1, 3)\n")
    config = load_config(cfg)
    plan = plan_sweep(config)
    assert plan.zip and [dict(p.values) for p in plan.points] == [
        {"plant.mass": 0.5, "plant.pole_length": 1}, {"plant.mass": 0.6, "plant.pole_length": 2}]
    assert all(p.config.sweep is None for p in plan.points)
    plan = plan_sweep(config, grid=["plant.mass=0.7,0.8"])
    assert [p.config.plant.mass for p in plan.points] == [0.7, 0.8]


def test_point_id_is_a_hash_of_the_canonical_config():
    a = plan_sweep(short(), grid=["plant.mass=1,1.0,2"])
    assert len(a.points) == 2  # 1 and 1.0 are one point
    b = plan_sweep(short({"name": "other"}), grid=["plant.mass=1.0"])
    assert a.points[0].id == b.points[0].id == config_id(a.points[0].config)
    assert a.points[0].id != a.points[1].id
    assert a.points[0].id != config_id(short())


def test_design_plant_path_starts_from_the_flown_plant():
    base = short({"plant": {"mass": 0.6, "pole_length": 0.9}})
    plan = plan_sweep(base, grid=["design_plant.mass=0.5,0.7"])
    for p, m in zip(plan.points, (0.5, 0.7)):
        assert p.config.plant.mass == 0.6 and p.config.design_plant.mass == m
        assert p.config.design_plant.pole_length == 0.9


def test_set_design_plant_key_starts_from_the_flown_plant_as_the_grid_does(tmp_path):
    """``--set design_plant.mass=...`` and ``--grid design_plant.mass=...`` are one point: the design
    plant copies the flown plant (here its pole length) and changes only the key given, so the
    sweep's row is what ``poledrone run`` of the point gives."""
    path = tmp_path / "base.yaml"
    path.write_text("name: dp\nplant: {mass: 0.6, pole_length: 0.9}\nsimulation: {duration: 0.5, dt: 0.001}\n")
    ran = load_config(path, overrides=["design_plant.mass=0.45"])
    assert ran.design_plant.pole_length == 0.9 and ran.design_plant.mass == 0.45 and ran.plant.mass == 0.6
    (point,) = plan_sweep(load_config(path), grid=["design_plant.mass=0.45"]).points
    assert point.id == config_id(ran)
    # the whole section given: exactly what it says (its own defaults for the keys it leaves out)
    whole = load_config(path, overrides=["design_plant={mass: 0.45}"])
    assert whole.design_plant.pole_length == 1.0


def test_design_plant_key_copies_the_flown_plant_whatever_the_order(tmp_path):
    """``design_plant.mass=0.45`` changes only the design mass: a ``plant`` key given after it in the
    same command (or a later grid axis) still reaches the design plant, as one given before it does."""
    path = tmp_path / "base.yaml"
    path.write_text("name: dp\nplant: {mass: 0.6}\nsimulation: {duration: 0.5, dt: 0.001}\n")
    for order in (["plant.pole_length=0.9", "design_plant.mass=0.45"], ["design_plant.mass=0.45", "plant.pole_length=0.9"]):
        c = load_config(path, overrides=order)
        assert (c.plant.pole_length, c.design_plant.pole_length, c.design_plant.mass) == (0.9, 0.9, 0.45), order
        (point,) = plan_sweep(load_config(path), grid=order).points
        assert (point.config.design_plant.pole_length, point.config.design_plant.mass) == (0.9, 0.45), order
        assert point.id == config_id(c)
    # a design plant the base already has (here from --set) is pinned: later plant keys fly only
    pinned = load_config(path, overrides=["design_plant.mass=0.45"])
    (point,) = plan_sweep(pinned, grid=["plant.pole_length=0.9"]).points
    assert (point.config.plant.pole_length, point.config.design_plant.pole_length) == (0.9, 1.0)


def test_bad_point_fails_whole_sweep_before_running(tmp_path):
    out = tmp_path / "s"
    r = invoke("sweep", CONFIGS / "circle.yaml", "--grid", "plant.mass=0.5,-1,0", "--grid", "plant.pole_length=1",
               "--out", out, "--set", "simulation.duration=0.5")
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("sweep point 2 of 3 (plant.mass=-1, plant.pole_length=1): plant.mass: must be > 0")
    assert lines[1].startswith("sweep point 3 of 3 (plant.mass=0, plant.pole_length=1): plant.mass:")
    assert not out.exists()
    r = invoke("sweep", CONFIGS / "circle.yaml", "--grid", "plant.bogus=1", "--out", out)
    assert r.exit_code == 2 and "plant.bogus: unknown key" in r.stderr


# --------------------------------------------------------------------------- running
def test_design_failed_row_and_the_sweep_goes_on(tmp_path):
    r = invoke("sweep", CONFIGS / "circle.yaml", "--grid", f"{GAIN_X}=0,500", "--out", tmp_path / "s",
               "--set", "simulation.duration=0.5", "--workers", "1")
    assert r.exit_code == 0, r.output
    rows = list(table(tmp_path / "s").values())
    failed = [row for row in rows if row["status"] == "design_failed"]
    assert len(failed) == 1 and failed[0][GAIN_X] == "0"
    assert "not detectable" in failed[0]["error"] and failed[0]["rms_position_error_m"] == ""
    ok = [row for row in rows if row["status"] == "completed"]
    assert len(ok) == 1 and ok[0]["error"] == "" and float(ok[0]["rms_position_error_m"]) > 0
    assert "status: completed 1, design_failed 1" in r.stdout


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_any_error_of_a_point_is_a_row_and_the_sweep_goes_on(tmp_path):
    # weights up to 1e300: squared, they overflow the cost (a design failure named, not a crash)
    outcome = sweep(short(duration=0.2), tmp_path / "s", grid=["controller.state_weights.vx=logspace(0, 300, 7)"])
    rows = table(tmp_path / "s")
    assert len(rows) == 7 and outcome.counts()["completed"] >= 1
    errors = [r["error"] for r in rows.values() if r["status"] == "design_failed"]
    assert any(e.startswith("Q_a is not finite: ") for e in errors), errors


def test_prepare_simulate_metrics_and_trace_errors_are_rows(tmp_path, monkeypatch):
    import poledrone.results.runfile
    import poledrone.results.metrics
    import poledrone.sim.simulate

    def mass(config):
        return round(config.plant.mass, 3)

    loop_matrices, simulate_prepared = poledrone.sim.simulate.loop_matrices, poledrone.sim.simulate.simulate_prepared
    compute_metrics, write_run = poledrone.results.metrics.compute_metrics, poledrone.results.runfile.write_run

    def bad_loop(config, d):
        if mass(config) == 0.6:
            raise RuntimeError("no\nloop")
        return loop_matrices(config, d)

    def bad_simulate(runs, **kw):
        if any(mass(r.config) == 0.7 for r in runs):
            raise FloatingPointError("blown up")
        return simulate_prepared(runs, **kw)

    def bad_metrics(result, *, config):
        if mass(config) == 0.8:
            raise KeyError("window")
        return compute_metrics(result, config=config)

    def bad_write(path, *, config, **kw):
        if mass(config) == 0.9:
            raise OSError(28, "No space left on device")
        return write_run(path, config=config, **kw)

    monkeypatch.setattr(poledrone.sim.simulate, "loop_matrices", bad_loop)
    monkeypatch.setattr(poledrone.sim.simulate, "simulate_prepared", bad_simulate)
    monkeypatch.setattr(poledrone.results.metrics, "compute_metrics", bad_metrics)
    monkeypatch.setattr(poledrone.results.runfile, "write_run", bad_write)
    out = tmp_path / "s"
    sweep(short(duration=0.2), out, grid=["plant.mass=0.5,0.6,0.7,0.8,0.9"], batch_size=5, save_traces="all")
    rows = {r["plant.mass"]: r for r in table(out).values()}
    assert {m: (r["status"], r["error"]) for m, r in rows.items()} == {
        "0.5": ("completed", ""),
        "0.6": ("simulation_failed", "RuntimeError: no loop"),
        "0.7": ("simulation_failed", "FloatingPointError: blown up"),  # alone; its group mates still ran
        "0.8": ("simulation_failed", "computing the metrics: KeyError: 'window'"),
        "0.9": ("completed", "trace file not written: OSError: [Errno 28] No space left on device"),
    }
    assert float(rows["0.9"]["rms_position_error_m"]) > 0
    assert {p.stem for p in out.glob("*.h5")} == {rows["0.5"]["id"]}


def test_loop_the_simulator_refuses_is_a_simulation_failed_row(tmp_path):
    # observer poles at -1e9 rad/s need ~8e5 RK4 substeps per ms: the simulator refuses that loop
    base = short({"observer": {"poles": [-1.0, -2.0, -5.0, -12.0]}}, duration=0.5)
    sweep(base, tmp_path / "s", grid=["observer.poles=[-1, -2, -5, -12],[-1e9, -2e9, -5, -12]"], batch_size=1)
    rows = list(table(tmp_path / "s").values())
    by_status = {r["status"]: r for r in rows}
    assert set(by_status) == {"completed", "simulation_failed"}
    assert "RK4 substeps" in by_status["simulation_failed"]["error"]


def _check_rows_match_single_runs(plan, rows):
    for p in plan.points:
        row = rows[p.id]
        single = run_experiment(p.config, write=False).metrics.flat()
        assert row["status"] == single["status"]
        assert set(single) - {"status"} == set(applicable_metrics(p.config))
        for key, value in single.items():
            if key == "status":
                continue
            got = float(row[key])
            assert (math.isnan(got) and math.isnan(value)) or abs(got - value) <= 1e-9 * max(1.0, abs(value)), key


def test_batched_sweep_rows_equal_single_runs(tmp_path):
    # at dt = 4 ms the input filters' pole_tau 1.5 ms needs 2 RK4 substeps and 3 ms needs 3:
    # same shapes, one batch, and each point must keep its own integration
    lead = [f"controller.input_weights.{u}.lead.pole_tau=0.0015,0.0015,0.003,0.003"
            for u in ("thrust", "tau_x", "tau_y", "tau_z")]
    grid = [*lead, f"{GAIN_X}=300,600,300,600"]
    base = short({"simulation": {"dt": 0.004}}, duration=1.0)
    plan = plan_sweep(base, grid=grid, zip_=True)
    subs = [substeps_for(fastest_mode(loop_matrices(p.config, design(p.config))), p.config.simulation.dt)
            for p in plan.points]
    assert subs == [2, 2, 3, 3]
    sweep(base, tmp_path / "a", grid=grid, zip_=True, batch_size=4)
    _check_rows_match_single_runs(plan, table(tmp_path / "a"))


def test_monte_carlo_batch_on_one_design_equals_single_runs(tmp_path):
    """One design flown by eight masses (the kernel stores the shared controller once): every row
    equals ``poledrone run`` of its point, including the heavy ones that sink out of their bounds."""
    base = short({"design_plant": {"mass": 0.5}, "simulation": {"bounds": {"z": [-0.05, 5.0]}}}, duration=1.0)
    grid = ["plant.mass=0.2,0.45,0.5,0.55,1.0,5.0,8.0,20.0"]
    plan = plan_sweep(base, grid=grid)
    sweep(base, tmp_path / "m", grid=grid, batch_size=8)
    rows = table(tmp_path / "m")
    assert len({r["status"] for r in rows.values()}) >= 2
    _check_rows_match_single_runs(plan, rows)


def test_batched_sweep_with_observer_and_noise_equals_single_runs(tmp_path):
    base = load_config(CONFIGS / "sweeps" / "observer_poles.yaml", overrides=["simulation.duration=1.0",
                                                                              "simulation.metrics_from=0.5"])
    grid = ["observer.poles=[-1,-2,-5,-12],[-10,-20,-50,-120],[[-5,5],[-5,-5],-20,-40]", "noise.seed=1,2"]
    plan = plan_sweep(base, grid=grid)
    assert len(plan.points) == 6
    sweep(base, tmp_path / "o", grid=grid, batch_size=6)
    rows = table(tmp_path / "o")
    _check_rows_match_single_runs(plan, rows)
    assert len({rows[p.id]["observer_rms_error.va"] for p in plan.points}) == 6


def test_resume_after_an_interrupted_sweep(tmp_path):
    base = short(duration=0.5)
    grid = [f"{GAIN_X}=linspace(200, 700, 6)"]
    with pytest.raises(SweepInterrupted) as err:
        sweep(base, tmp_path / "s", grid=grid, batch_size=2, reporter=Quiet(stop_after=2))
    assert "2 of 6 points" in str(err.value)
    text = (tmp_path / "s" / "metrics.csv").read_text()
    assert text.endswith("\n") and len(text.splitlines()) == 3  # header + the finished batch
    first = table(tmp_path / "s")
    with pytest.raises(SweepError):
        sweep(base, tmp_path / "empty", grid=grid, resume=True)
    reporter = Quiet()
    outcome = sweep(base, tmp_path / "s", grid=grid, resume=True, reporter=reporter)
    assert (outcome.ran, outcome.skipped, reporter.total, reporter.skipped) == (4, 2, 4, 2)
    resumed = table(tmp_path / "s")
    assert len(resumed) == 6 and all(resumed[k] == v for k, v in first.items())
    sweep(base, tmp_path / "ref", grid=grid)
    assert resumed == table(tmp_path / "ref")  # same rows as an uninterrupted sweep
    again = sweep(base, tmp_path / "s", grid=grid)  # running again into the folder: nothing to do
    assert (again.ran, again.skipped, len(again.rows)) == (0, 6, 6)


def test_cut_off_last_line_is_dropped_and_rerun(tmp_path):
    base = short(duration=0.5)
    grid = ["plant.mass=0.5,0.6,0.7"]
    sweep(base, tmp_path / "s", grid=grid)
    path = tmp_path / "s" / "metrics.csv"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-1]) + lines[-1][:25])  # a kill in the middle of the last write
    outcome = sweep(base, tmp_path / "s", grid=grid)
    assert (outcome.ran, outcome.skipped) == (1, 2)
    assert path.read_text().count("\n") == 4 and path.read_text().endswith("\n")


def _sweep_process(out: Path, *, duration: float, workers: int) -> subprocess.Popen:
    """A 40-point circle sweep in a subprocess, one point per batch, into ``out``."""
    args = [sys.executable, "-m", "poledrone", "sweep", str(CONFIGS / "circle.yaml"),
            "--grid", f"{GAIN_X}=linspace(200, 800, 40)", "--set", f"simulation.duration={duration}",
            "--workers", str(workers), "--batch-size", "1", "--out", str(out)]
    return subprocess.Popen(args, cwd=out.parent, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_rows(proc: subprocess.Popen, path: Path, *, lines: int = 2, timeout: float = 120.0) -> Path:
    """Wait until ``path`` holds ``lines`` lines (header + rows) or ``proc`` ends; returns ``path``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and path.read_text().count("\n") >= lines:
            break
        time.sleep(0.02)
    return path


def test_ctrl_c_exits_130_and_keeps_the_table(tmp_path):
    out = tmp_path / "s"
    proc = _sweep_process(out, duration=3.0, workers=1)
    path = _wait_for_rows(proc, out / "metrics.csv")
    proc.send_signal(signal.SIGINT)
    t0 = time.monotonic()
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, (stdout, stderr)
    assert time.monotonic() - t0 < 10
    assert "interrupted:" in stderr and "Traceback" not in stderr
    header, rows = read_rows(path)
    text = path.read_text()
    assert text.endswith("\n") and len(text.splitlines()) == len(rows) + 1
    assert 1 <= len(rows) < 40 and all(r["status"] == "completed" for r in rows)
    base = load_config(CONFIGS / "circle.yaml", overrides=["simulation.duration=3.0"])
    outcome = sweep(base, out, grid=[f"{GAIN_X}=linspace(200, 800, 40)"], resume=True)
    assert outcome.skipped == len(rows) and outcome.ran == 40 - len(rows)


def test_second_ctrl_c_during_the_shutdown_still_gives_the_resume_hint(tmp_path, monkeypatch):
    from poledrone.sweep.runners import InProcess

    handler = signal.getsignal(signal.SIGINT)

    def exit_with_a_second_ctrl_c(self, *exc):
        signal.raise_signal(signal.SIGINT)  # ignored once the sweep is interrupted

    monkeypatch.setattr(InProcess, "__exit__", exit_with_a_second_ctrl_c)
    try:
        sweep(short(duration=0.2), tmp_path / "s", grid=["plant.mass=0.5,0.6,0.7"], batch_size=1,
              reporter=Quiet(stop_after=1))
    except KeyboardInterrupt as exc:  # a bare KeyboardInterrupt would stop pytest itself: catch it
        caught = exc
    assert isinstance(caught, SweepInterrupted), repr(caught)
    assert "1 of 3 points are in" in str(caught) and "run the same command again to resume" in str(caught)
    assert signal.getsignal(signal.SIGINT) is handler  # restored after the sweep


class _InterruptWhenWriting(Quiet):
    """Sends Ctrl-C to the main thread once a worker is inside io.write_run (the flag file exists)."""

    def __init__(self, flag: Path):
        super().__init__()
        self.flag = flag

    def start(self, **kw):
        super().start(**kw)
        main = threading.main_thread().ident

        def watch():
            deadline = time.monotonic() + 60
            while not self.flag.exists() and time.monotonic() < deadline:
                time.sleep(0.01)
            signal.pthread_kill(main, signal.SIGINT)

        threading.Thread(target=watch, daemon=True).start()


@pytest.mark.parametrize("stuck", [False, True], ids=["worker-unwinds", "worker-killed"])
def test_ctrl_c_with_a_pool_leaves_no_partial_trace_files(tmp_path, monkeypatch, stuck):
    import poledrone.results.runfile
    import poledrone.sweep.runners

    flag = tmp_path / "writing"

    def slow_write(f, **kw):  # inherited by the forked workers: the .tmp file exists while this sleeps
        if stuck:  # a worker that cannot see SIGTERM (as inside compiled code): the parent kills it
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
        flag.touch()
        time.sleep(60)

    monkeypatch.setattr(poledrone.results.runfile, "_write", slow_write)
    if stuck:
        monkeypatch.setattr(poledrone.sweep.runners, "TERMINATE_GRACE_S", 0.5, raising=False)
    else:  # only the worker's own SIGTERM handler may clean up
        monkeypatch.setattr(poledrone.sweep.runners, "PARTIAL_TRACES", "no-such-file", raising=False)
    out = tmp_path / "s"
    t0 = time.monotonic()
    with pytest.raises(SweepInterrupted):
        sweep(short(duration=0.2), out, grid=["plant.mass=0.5,0.6,0.7,0.8"], workers=2, batch_size=1,
              save_traces="all", reporter=_InterruptWhenWriting(flag))
    assert time.monotonic() - t0 < 30
    assert flag.exists() and not [p.name for p in out.iterdir() if p.suffix == ".tmp"]


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == pid and b"poledrone" in cmdline:
            out.append(int(stat.parent.name))
    return out


def test_killed_pool_worker_is_a_one_line_error_not_a_hang(tmp_path):
    out = tmp_path / "s"
    proc = _sweep_process(out, duration=1.0, workers=2)
    try:
        path = _wait_for_rows(proc, out / "metrics.csv")
        workers = _children(proc.pid)
        assert workers, "no worker process found"
        os.kill(workers[0], signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=60)  # multiprocessing.Pool waited here forever
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 1, (stdout, stderr)
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: cannot simulate: a sweep worker process died"), stderr
    assert "points are in" in lines[0] and lines[0].endswith("run the same command again to resume")
    header, rows = read_rows(path)
    assert path.read_text().endswith("\n") and 1 <= len(rows) < 40
    assert not _children(proc.pid)


def test_closed_stdout_does_not_stop_the_sweep(tmp_path):
    class Pipe:
        """A stream whose reader leaves after two lines."""

        def __init__(self):
            self.lines = 0

        def write(self, text):
            if self.lines >= 2:
                raise BrokenPipeError(32, "Broken pipe")
            self.lines += text.count("\n")

        def flush(self):
            pass

    reporter = LineReporter(Pipe())
    outcome = sweep(short(duration=0.2), tmp_path / "s", grid=["plant.mass=0.5,0.6,0.7,0.8"], batch_size=1,
                    reporter=reporter)
    assert reporter.quiet and outcome.ran == 4 and len(table(tmp_path / "s")) == 4


def test_cli_sweep_piped_into_head_completes_the_table(tmp_path):
    out = tmp_path / "s"
    cmd = (f"'{sys.executable}' -m poledrone sweep '{CONFIGS / 'circle.yaml'}' --grid 'plant.mass=linspace(0.5, 0.8, 16)'"
           f" --set simulation.duration=0.3 --workers 1 --batch-size 1 --out '{out}' | head -2 >/dev/null;"
           " echo \"rc=${PIPESTATUS[0]}\" >&2")
    r = subprocess.run(["bash", "-c", cmd], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.stderr.strip().splitlines()[-1] == "rc=0", r.stderr
    assert "Traceback" not in r.stderr and "BrokenPipe" not in r.stderr
    assert len(table(out)) == 16


def test_added_values_extend_sweep_yaml_and_the_counts(tmp_path):
    base, out = short(duration=0.2), tmp_path / "s"
    sweep(base, out, grid=["plant.mass=0.5,0.6,0.7"])
    outcome = sweep(base, out, grid=["plant.mass=0.6,0.8"])
    assert (outcome.ran, outcome.skipped, len(outcome.rows)) == (1, 1, 2)
    assert outcome.summary_lines()[0].startswith("sweep test: 2 points (1 run now, 1 already done) in ")
    spec = yaml.safe_load((out / "sweep.yaml").read_text())
    assert spec["sweep"] == {"grid": {"plant.mass": [0.5, 0.6, 0.7, 0.8]}, "zip": False}
    again = sweep(base, out, grid=["plant.mass=0.5"])
    assert again.summary_lines()[0].startswith("sweep test: 1 points (0 run now, 1 already done) in ")
    whole = sweep(load_config(out / "sweep.yaml"), out)  # the stored spec holds every point of the table
    assert (whole.ran, whole.skipped, len(table(out))) == (0, 4, 4)
    assert yaml.safe_load((out / "sweep.yaml").read_text())["sweep"] == spec["sweep"]


def test_merged_grid_of_products_zips_and_both():
    def plan(grid, zip_=False):
        return plan_sweep(short(duration=0.2), grid=grid, zip_=zip_)

    new = plan(["plant.mass=0.6,0.7", "plant.pole_length=1.0,1.2"], zip_=True)
    assert merged_grid(new, None) == ({"plant.mass": [0.6, 0.7], "plant.pole_length": [1.0, 1.2]}, True)
    zipped = ({"plant.mass": [0.5, 0.6], "plant.pole_length": [1.0, 1.0]}, True)
    assert merged_grid(new, zipped) == ({"plant.mass": [0.5, 0.6, 0.7], "plant.pole_length": [1.0, 1.0, 1.2]}, True)
    product = ({"plant.pole_length": [1.0], "plant.mass": [0.5, 1]}, False)  # stored path order kept
    assert merged_grid(plan(["plant.mass=1.0,0.8", "plant.pole_length=1.0"]), product) == (
        {"plant.pole_length": [1.0], "plant.mass": [0.5, 1, 0.8]}, False)  # 1.0 is the stored 1
    assert merged_grid(new, product) == (  # a product and a zip: every point, zipped
        {"plant.pole_length": [1.0, 1.0, 1.0, 1.2], "plant.mass": [0.5, 1, 0.6, 0.7]}, True)
    assert merged_grid(plan(["plant.mass=0.5,0.7", "plant.pole_length=1.0,1.2"], zip_=True), product) == (
        {"plant.pole_length": [1.0, 1.0, 1.2], "plant.mass": [0.5, 1, 0.7]}, True)  # (0.5, 1.0) is there
    assert merged_grid(plan(["plant.mass=0.6"]), product) == ({"plant.mass": [0.6]}, False)  # other paths: new


def test_resume_accepts_points_with_fewer_metric_columns(tmp_path):
    base, out = short(duration=0.2), tmp_path / "s"
    first = sweep(base, out, grid=["reference.kind=circle,setpoint", "plant.mass=0.5"])
    header = read_rows(out / "metrics.csv")[0]
    assert "mean_radius_m" in header and "settling_time_s" in header
    outcome = sweep(base, out, grid=["reference.kind=circle", "plant.mass=0.6"])  # circle metrics only
    assert (outcome.ran, outcome.skipped) == (1, 0)
    new_header, rows = read_rows(out / "metrics.csv")
    assert new_header == header and len(rows) == 3
    row = rows[-1]
    assert row["plant.mass"] == "0.6" and row["settling_time_s"] == "" and float(row["mean_radius_m"]) > 0
    assert first.plan.header == header
    with pytest.raises(SweepError) as err:  # a metric the table has no column for
        sweep(base, tmp_path / "c", grid=["reference.kind=circle", "plant.mass=0.5"])
        sweep(base, tmp_path / "c", grid=["reference.kind=setpoint", "plant.mass=0.5"])
    assert "columns differ" in err.value.problems[0] and "no column for final_position_error_m" in err.value.problems[0]


def test_read_rows_ignores_a_last_line_cut_inside_a_character(tmp_path):
    path = tmp_path / "metrics.csv"
    path.write_bytes("id,error\na,ok\nb,\u00b5 too small".encode("utf-8")[:-11])  # cut inside the 2-byte \u00b5
    assert read_rows(path) == (("id", "error"), [{"id": "a", "error": "ok"}])


def test_folder_of_another_base_config_is_refused(tmp_path):
    args = ["sweep", CONFIGS / "circle.yaml", "--grid", "plant.mass=0.5", "--out", tmp_path / "s", "--workers", "1",
            "--set", "simulation.duration=0.5"]
    assert invoke(*args).exit_code == 0
    r = invoke(*args, "--set", "plant.pole_length=0.9")
    assert r.exit_code == 2 and "holds another sweep" in r.stderr and "base config differs" in r.stderr
    r = invoke(*args[:2], "--grid", "plant.pole_length=1.0", *args[4:])
    assert r.exit_code == 2 and "columns differ" in r.stderr
    r = invoke("sweep", CONFIGS / "circle.yaml", "--grid", "plant.mass=0.5", "--out", tmp_path / "none", "--resume")
    assert r.exit_code == 2 and "no sweep to resume" in r.stderr


def test_save_traces_none_failed_all(tmp_path):
    base = short(duration=0.5)
    grid = ["simulation.initial_state.a=0.0,0.85"]  # a = 0.85 m (58 deg): the pole drops within 0.1 s
    for mode, expected in (("none", set()), ("failed", {"pole_dropped"}), ("all", {"pole_dropped", "completed"})):
        out = tmp_path / mode
        sweep(base, out, grid=grid, save_traces=mode)
        rows = table(out)
        assert {r["status"] for r in rows.values()} == {"pole_dropped", "completed"}
        files = {p.stem for p in out.glob("*.h5")}
        assert files == {k for k, r in rows.items() if r["status"] in expected}
    with pytest.raises(ConfigError):
        sweep(base, tmp_path / "bad", grid=grid, save_traces="some")


def test_failed_points_are_flown_again_for_their_traces_and_match_a_run(tmp_path):
    """With save_traces=failed a batch flies without traces and flies its failed points again with
    them: each failed point's file holds the trace of ``poledrone run`` of that point bit for bit,
    and its row the metrics of that run (batched with points that completed)."""
    from poledrone.model.names import STATE_NAMES
    from poledrone.results.runfile import read_traces

    base = short(duration=0.5)
    grid = ["simulation.initial_state.a=0.0,0.85,0.86,0.02"]  # 0.85 and 0.86 m: the pole drops within 0.1 s
    sweep(base, tmp_path / "s", grid=grid, save_traces="failed", batch_size=4)
    rows = table(tmp_path / "s")
    failed = {k for k, r in rows.items() if r["status"] != "completed"}
    assert len(failed) == 2 and {p.stem for p in (tmp_path / "s").glob("*.h5")} == failed
    for p in plan_sweep(base, grid=grid).points:
        if p.id not in failed:
            continue
        alone = run_experiment(p.config, write=False).result
        time, signals, _ = read_traces(tmp_path / "s" / f"{p.id}.h5")
        assert (time == alone.time).all() and 1 < time.size < 100  # dropped early
        for i, name in enumerate(STATE_NAMES):
            assert (signals[name] == alone.states[:, i]).all(), name
    _check_rows_match_single_runs(plan_sweep(base, grid=grid), rows)


def test_cli_lines_per_point_summary_and_saved_spec(tmp_path):
    out = tmp_path / "s"
    r = invoke("sweep", CONFIGS / "circle.yaml", "--grid", "plant.mass=0.5,0.55,0.6", "--out", out,
               "--workers", "1", "--set", "simulation.duration=0.5", "--rank-by", "max_tilt_deg")
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    assert lines[0] == "sweep circle: 3 points to run (0 already in the table)"
    assert [l.split()[0] for l in lines[1:4]] == ["[1/3]", "[2/3]", "[3/3]"]
    assert "status: completed 3" in r.stdout and "top 3 by max_tilt_deg:" in r.stdout
    spec = yaml.safe_load((out / "sweep.yaml").read_text())
    assert spec["sweep"] == {"grid": {"plant.mass": [0.5, 0.55, 0.6]}, "zip": False}
    assert spec["simulation"]["duration"] == 0.5 and load_config(out / "sweep.yaml")
    r = invoke("sweep", CONFIGS / "circle.yaml", "--grid", "plant.mass=0.5", "--out", out, "--rank-by", "bogus")
    assert r.exit_code == 2 and "--rank-by bogus: not a metric" in r.stderr


def test_local_pool_gives_the_in_process_rows(tmp_path):
    base = short(duration=0.5)
    grid = [f"{GAIN_X}=300,500,700", "plant.mass=0.5,0.6"]
    sweep(base, tmp_path / "one", grid=grid)
    outcome = sweep(base, tmp_path / "two", grid=grid, workers=2, batch_size=2)
    assert outcome.ran == 6 and table(tmp_path / "two") == table(tmp_path / "one")


@pytest.mark.skipif(sys.platform != "linux", reason="forked workers: Linux")
def test_forked_workers_do_not_warm_up_again(tmp_path, monkeypatch):
    """The parent warms the kernels before the fork; a forked worker starts with them."""
    import poledrone.sweep.batch as batch

    warmed = tmp_path / "warmed"
    real = batch.warm

    def recording(**kw):
        with open(warmed, "a") as f:
            f.write(f"{os.getpid()}\n")
        real(**kw)

    monkeypatch.setattr(batch, "warm", recording)
    monkeypatch.setattr("poledrone.sweep.runners.warm", recording)
    outcome = sweep(short(duration=0.2), tmp_path / "s", grid=["plant.mass=0.5,0.55,0.6,0.65"], workers=2,
                    batch_size=1)
    assert outcome.ran == 4
    assert warmed.read_text().split() == [str(os.getpid())]


def test_dask_cluster_sweep_resume_and_interrupt(tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr("poledrone.sweep.runners.CONNECT_TIMEOUT_S", 1.0)
    base = short(duration=0.5)
    grid = ["plant.mass=0.5,0.55,0.6,0.65"]
    sweep(base, tmp_path / "here", grid=grid)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, host="127.0.0.1",
                                  protocol="tcp", dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        with pytest.raises(SweepInterrupted):
            sweep(base, tmp_path / "dask", grid=grid, scheduler=address, batch_size=1, reporter=Quiet(stop_after=1))
        done = table(tmp_path / "dask")
        assert 1 <= len(done) < 4
        outcome = sweep(base, tmp_path / "dask", grid=grid, scheduler=address, batch_size=1)
        assert outcome.skipped == len(done) and outcome.ran == 4 - len(done)
    assert table(tmp_path / "dask") == table(tmp_path / "here")
    with pytest.raises(SweepError) as err:
        sweep(base, tmp_path / "x", grid=grid, scheduler="tcp://127.0.0.1:9")
    assert "cannot connect" in err.value.problems[0]


# --------------------------------------------------------------------------- shipped sweeps
def test_shipped_sweep_configs():
    notch = plan_sweep(load_config(CONFIGS / "sweeps" / "notch_gain.yaml"))
    assert notch.zip and len(notch.points) >= 16 and notch.base.reference.kind == "circle"
    for p in notch.points:
        w = p.config.controller.state_weights
        assert w["x"].resonator.gain == w["y"].resonator.gain
    obs = plan_sweep(load_config(CONFIGS / "sweeps" / "observer_poles.yaml"))
    assert obs.base.reference.kind == "setpoint" and set(obs.base.noise.signals) == {"a", "b"}
    assert [a.key for a in obs.axes] == ["observer.poles"] and len(obs.points) >= 4
    assert "observer_rms_error.va" in obs.metric_columns


def test_default_output_folder_is_results_sweeps_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = invoke("sweep", CONFIGS / "circle.yaml", "--grid", "plant.mass=0.5", "--workers", "1",
               "--set", "simulation.duration=0.5")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "results" / "sweeps" / "circle" / "metrics.csv").exists()
    assert os.path.exists(tmp_path / "results" / "sweeps" / "circle" / "sweep.yaml")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
@pytest.mark.parametrize("keep", [True, False])
def test_a_worker_keeps_freed_trace_memory_for_the_next_batch(keep):
    """In a fresh process (a worker's settings are its own): with the thresholds raised, a second
    48-MB block (a batch's states) reuses the freed first one, so touching it takes (almost) no
    page faults; without them it is mapped afresh and faults like the first."""
    code = f"""
import resource, numpy as np
from poledrone.sweep.batch import keep_freed_memory
if {keep}:
    assert keep_freed_memory()
faults = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_minflt
f0 = faults(); a = np.ones(6_000_000); first = faults() - f0; del a
f0 = faults(); b = np.ones(6_000_000); second = faults() - f0
print(first, second)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    first, second = map(int, out.stdout.split())
    assert first >= 20  # 48 MB: at least 24 huge pages (or 11 719 small ones)
    assert (second < first / 4) if keep else (second > first / 2)


def test_a_worker_keeps_one_blas_thread_after_the_setting_is_collected():
    """In a fresh process with two BLAS threads: a pool worker's setting survives a garbage
    collection (entering the context manager without ``with``, as it did, was undone when it
    was collected), while ``blas_threads`` restores the count on leaving its block."""
    code = """
import gc, json, numpy, scipy.linalg
from poledrone.sweep.batch import _openblas, blas_threads, init_worker
libs = _openblas()
count = lambda: [getattr(lib, name % "get")() for lib, name in libs]
with blas_threads(1):
    inside = count()
after_with = count()
blas_threads(1).__enter__(); gc.collect()
after_enter = count()
init_worker(None); gc.collect()
print(json.dumps([len(libs), inside, after_with, after_enter, count()]))
"""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr
    n, inside, after_with, after_enter, pinned = json.loads(out.stdout)
    if n == 0:
        pytest.skip("no OpenBLAS loaded (numpy built against another BLAS)")
    assert inside == [1] * n and pinned == [1] * n
    assert after_with == [2] * n and after_enter == [2] * n  # what init_worker used to do: undone


def test_plan_counts_each_points_run_warnings():
    """The warnings ``poledrone run`` gives a point, counted over the sweep's points."""
    plan = plan_sweep(short(duration=2.5), grid=["simulation.dt=0.001,0.02,0.025"])
    assert [n for _, n in plan.warnings] == [1, 1]
    assert plan.warning_lines() == (
        "1 of 3 points: simulation.dt = 0.02 s is coarser than 0.01 s: the traces, the pole and bounds checks "
        "and every metric see the run only every dt",
        "1 of 3 points: simulation.dt = 0.025 s is coarser than 0.01 s: the traces, the pole and bounds checks "
        "and every metric see the run only every dt",
    )
    thin = plan_sweep(short(duration=2.0), grid=["simulation.metrics_from=1.99,1.995", "plant.mass=0.5,0.6"])
    assert [line.split(":")[0] for line in thin.warning_lines()] == ["2 of 4 points", "2 of 4 points"]
    assert all("fewer than 20" in line for line, _ in thin.warnings)
    assert plan_sweep(short(duration=2.0), grid=["plant.mass=0.5,0.6"]).warnings == ()


def test_cli_sweep_says_the_points_warnings_on_stderr(tmp_path):
    r = invoke("sweep", CONFIGS / "circle.yaml", "--grid", "plant.mass=0.5,0.6", "--out", tmp_path / "coarse",
               "--workers", "1", "--set", "simulation.duration=2", "--set", "simulation.dt=0.02")
    assert r.exit_code == 0, r.output
    assert r.stderr.count("warning:") == 1
    assert "warning: every point: simulation.dt = 0.02 s is coarser than 0.01 s" in r.stderr
    assert "warning" not in r.stdout
    r = invoke("sweep", CONFIGS / "circle.yaml", "--grid", "plant.mass=0.5,0.6", "--out", tmp_path / "fine",
               "--workers", "1", "--set", "simulation.duration=0.5")
    assert r.exit_code == 0 and "warning" not in r.stderr, r.output


def test_the_plan_labels_each_point_with_the_design_id_a_worker_would_compute():
    """The plan labels a point's design from its resolved dict (computed once per point) and ships
    the label with the task; it is the label ``design_id`` gives the point's config alone, for
    points with and without a design plant and an observer."""
    from poledrone.config.loader import resolved_dict
    from poledrone.sweep.batch import design_id, design_key
    from poledrone.sweep.batching import make_batches

    base = short({"observer": {"poles": [-1.0, -2.0, -5.0, -12.0]}}, duration=0.2)
    plan = plan_sweep(base, grid=["plant.mass=0.45,0.5", "design_plant=null,{mass: 0.5}"])
    labels = {plan.points.ids[k]: plan.points.design_keys[plan.points.designs[k]] for k in range(len(plan.points))}
    # 0.45 kg designed on itself; the other three fly one design: 0.5 kg, as design plant or as the plant itself
    assert sorted(collections.Counter(labels.values()).values()) == [1, 3]
    for k, point in enumerate(plan.points):
        assert labels[point.id] == design_id(point.config)
        assert design_key(point.config) == design_key(point.config, resolved_dict(point.config))
    tasks = [t for b in make_batches(plan.points, workers=1, batch_size=2, traces_dir=Path("."), save_traces="none")
             for t in b.tasks]
    assert {t.id: t.design for t in tasks} == labels


def test_a_label_is_reused_only_while_its_parts_equal_the_last_points():
    from poledrone.sweep.batching import same_as_last

    calls = []
    label = same_as_last(lambda config, resolved: calls.append(resolved["k"]) or f"L{resolved['k']}",
                         lambda config, resolved: [resolved["k"]])
    got = [label(None, {"k": k}) for k in (1, 1, 2, 2, 1, 3)]
    assert got == ["L1", "L1", "L2", "L2", "L1", "L3"] and calls == [1, 2, 1, 3]
    # and in a plan: structure groups split exactly where a point's structure changes
    plan = plan_sweep(short(duration=0.1), grid=["controller.sample_time=null,0.01", "plant.mass=0.4,0.5"])
    structure = [plan.points.groups[k] for k in range(len(plan.points))]
    assert structure == [0, 0, 1, 1]


def test_a_sweep_without_traces_compiles_only_the_integrator_without_logs():
    """A process that runs batches keeping no traces loads (or compiles) one integrator: its
    stability pre-check goes through the same one; a failed point (save_traces=failed) then
    brings in the integrator with logs, for its file."""
    code = """
import json
from poledrone.sim import kernel
from poledrone.sweep.batch import Batch, Task, run_batch, warm
from poledrone.sweep.plan import plan_sweep
from poledrone.config.loader import config_from_dict
warm(save_traces="none")
seen = [len(kernel.integrate.signatures)]
plan = plan_sweep(config_from_dict({"simulation": {"duration": 0.2}}),
                  grid=["simulation.initial_state.a=0.0,0.85"])
tasks = tuple(Task(id=p.id, values=p.values, config=plan.points.data(k)) for k, p in enumerate(plan.points))
for mode, keep in (("none", tasks), ("failed", tasks[:1]), ("failed", tasks)):
    rows = run_batch(Batch(tasks=keep, traces_dir="TRACES", save_traces=mode))
    seen.append(len(kernel.integrate.signatures))
print(json.dumps([seen, sorted(r.status for r in rows)]))
"""
    import json
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, "-c", code.replace("TRACES", tmp)], capture_output=True, text=True,
                             timeout=300, env={**os.environ, "MPLBACKEND": "Agg"})
    assert out.returncode == 0, out.stderr
    seen, statuses = json.loads(out.stdout.strip().splitlines()[-1])
    assert statuses == ["completed", "pole_dropped"]
    # one integrator until a point fails and its file needs the logs
    assert seen == [1, 1, 1, 2]


def test_batches_are_larger_when_no_traces_are_kept():
    """About four batches per worker, capped at 32 points when traces may be written and at 64
    when none are (no logs: more lanes share an evaluation's fixed cost)."""
    from poledrone.sweep.batching import make_batches

    plan = plan_sweep(short(duration=0.1), grid=["plant.mass=linspace(0.4, 0.6, 600)"])
    sizes = {mode: {len(b.tasks) for b in make_batches(plan.points, workers=2, batch_size=None, traces_dir=Path("."),
                                                        save_traces=mode)}
             for mode in ("none", "failed", "all")}
    assert max(sizes["none"]) == 64 and max(sizes["failed"]) == max(sizes["all"]) == 32
    few = plan_sweep(short(duration=0.1), grid=["plant.mass=linspace(0.4, 0.6, 40)"])
    assert {len(b.tasks) for b in make_batches(few.points, workers=2, batch_size=None, traces_dir=Path("."),
                                               save_traces="none")} == {5}  # 40 points: 8 batches of 5


def test_a_shared_design_is_computed_once_per_sweep(tmp_path, monkeypatch):
    """Points that fly one design (a fixed design plant, the flown mass swept) get it from the sweep:
    designed once however many batches they fill, with the rows of points that design for themselves."""
    import poledrone.control.design as cd

    calls = []
    real = cd.design

    def counting(config, **kw):
        calls.append(config.plant.mass)
        return real(config, **kw)

    monkeypatch.setattr(cd, "design", counting)
    base = short({"design_plant": {"mass": 0.5}}, duration=0.3)
    grid = ["plant.mass=0.44,0.47,0.5,0.53,0.56,0.59"]
    sweep(base, tmp_path / "shared", grid=grid, batch_size=2)
    assert len(calls) == 1
    calls.clear()
    # the same points one batch each, designed in each batch: equal rows
    from poledrone.sweep.batch import Batch, Task, run_batch
    plan = plan_sweep(base, grid=grid)
    alone = {}
    for k in range(len(plan.points)):
        row, = run_batch(Batch(tasks=(Task(id=plan.points.ids[k], values=plan.points.values[k],
                                           config=plan.points.data(k)),), traces_dir=str(tmp_path), save_traces="none"))
        alone[row.id] = (row.status, row.metrics)
    assert len(calls) == len(plan.points)
    shared = {r["id"]: r for r in table(tmp_path / "shared").values()}
    for pid, (status, metrics) in alone.items():
        assert shared[pid]["status"] == status
        for name, value in metrics:
            if isinstance(value, float):
                assert float(shared[pid][name]) == value or (math.isnan(value) and shared[pid][name] in ("", "nan")), name
            else:
                assert shared[pid][name] == str(value), name


def test_a_shared_design_that_fails_is_reported_by_each_point(tmp_path):
    base = short({"design_plant": {"mass": 0.5}}, duration=0.3)
    sweep(base, tmp_path / "s", grid=[f"{GAIN_X}=0", "plant.mass=0.45,0.5,0.55"], batch_size=1)
    rows = table(tmp_path / "s").values()
    assert [r["status"] for r in rows] == ["design_failed"] * 3
    assert all("not detectable" in r["error"] for r in rows)


def test_batches_carry_a_design_only_when_several_batches_fly_it(tmp_path):
    from poledrone.sweep.batching import make_batches

    def batches(plan, size):
        return list(make_batches(plan.points, workers=1, batch_size=size, traces_dir=tmp_path, save_traces="none"))

    base = short({"design_plant": {"mass": 0.5}}, duration=0.3)
    # the flown mass inner: each gain's design is flown by two adjacent points, in one batch: its worker designs it
    inner = batches(plan_sweep(base, grid=[f"{GAIN_X}=300,500,700", "plant.mass=0.45,0.55"]), 2)
    assert len(inner) == 3 and all(b.designs == () for b in inner)
    # the flown mass outer: each design is flown in both batches, designed once and sent with each
    outer = batches(plan_sweep(base, grid=["plant.mass=0.45,0.55", f"{GAIN_X}=300,500,700"]), 3)
    assert [len(b.designs) for b in outer] == [3, 3]
    assert all(a[0] == b[0] and a[1] is b[1] for a, b in zip(outer[0].designs, outer[1].designs))
    # every point its own design: none sent
    assert all(b.designs == () for b in batches(plan_sweep(short(duration=0.3), grid=["plant.mass=0.44,0.47,0.5"]), 1))


def test_a_sweep_says_at_most_five_warning_lines():
    # every point's window holds a different number of samples: 20 distinct warnings
    plan = plan_sweep(short(duration=0.2), grid=["simulation.metrics_from=linspace(0.181, 0.1995, 20)"])
    assert len(plan.warnings) >= 6
    lines = plan.warning_lines()
    assert len(lines) == 5 and all("fewer than 20" in line for line in lines[:4])
    rest = plan.warnings[4:]
    assert lines[4] == f"... and {len(rest)} more warnings of the kinds above, {sum(n for _, n in rest)} in all"


def test_the_sweep_holds_a_bounded_number_of_shared_designs(tmp_path, monkeypatch):
    import poledrone.sweep.batching as batching
    from poledrone.sweep.batching import make_batches

    monkeypatch.setattr(batching, "MAX_SHARED", 2)
    base = short({"design_plant": {"mass": 0.5}}, duration=0.3)
    plan = plan_sweep(base, grid=["plant.mass=0.45,0.55", f"{GAIN_X}=300,400,500,600"])  # designs flown in 2 batches
    built = list(make_batches(plan.points, workers=1, batch_size=1, traces_dir=tmp_path, save_traces="none"))
    assert [len(b.designs) for b in built] == [1, 1, 0, 0, 1, 1, 0, 0]  # two held, the others left to the workers
