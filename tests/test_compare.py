"""poledrone compare: run JSON and sweep tables, tolerances and directions, exit codes 0/1/2."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import fields
from pathlib import Path

import pytest
from typer.testing import CliRunner

from conftest import ROOT, short
from poledrone.cli import app
from poledrone.results.compare import DIRECTIONS, compare_files, load_tolerances
from poledrone.experiment import run_experiment
from poledrone.results.metrics import OBSERVED, Metrics

runner = CliRunner()


def invoke(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output
    return result


@pytest.fixture(scope="module")
def run_metrics() -> dict:
    """A real run's metrics as ``run --json`` prints them (with an observer: nested entries)."""
    config = short({"observer": {"poles": [-10, -20, -50, -120]}}, duration=1.0)
    return json.loads(json.dumps(run_experiment(config, write=False).metrics.as_dict()))


def write_json(path: Path, data) -> Path:
    path.write_text(json.dumps(data))
    return path


def write_csv(path: Path, rows: list[dict]) -> Path:
    header = ["id", "plant.mass", "rms_position_error_m", "max_tilt_deg", "phase_lag_deg", "status", "error"]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, header)
        w.writeheader()
        for row in rows:
            w.writerow({k: row.get(k, "") for k in header})
    return path


SWEEP = [
    {"id": "aaa", "plant.mass": "0.5", "rms_position_error_m": "0.05", "max_tilt_deg": "24.0", "phase_lag_deg": "3.0",
     "status": "completed"},
    {"id": "bbb", "plant.mass": "0.6", "rms_position_error_m": "0.06", "max_tilt_deg": "25.0", "phase_lag_deg": "-2.0",
     "status": "completed"},
    {"id": "ccc", "plant.mass": "0.0", "status": "design_failed", "error": "R_a is not positive definite"},
]


# --------------------------------------------------------------------------- run JSON
def test_identical_runs_exit_0(tmp_path, run_metrics):
    base = write_json(tmp_path / "base.json", run_metrics)
    r = invoke("compare", base, base)
    assert r.exit_code == 0, r.output
    assert "nothing changed beyond tolerance" in r.stdout and "| metric |" not in r.stdout
    r = invoke("compare", base, base, "--all")
    assert r.exit_code == 0
    assert "| metric | base | new | change | verdict |" in r.stdout
    assert "| `observer_rms_error.va` |" in r.stdout and "| `status` | completed | completed |" in r.stdout


def test_regression_exit_1_only_changed_rows(tmp_path, run_metrics):
    new = dict(run_metrics, rms_position_error_m=run_metrics["rms_position_error_m"] * 1.1,
               max_tilt_deg=run_metrics["max_tilt_deg"] * 0.9)
    base = write_json(tmp_path / "base.json", run_metrics)
    r = invoke("compare", base, write_json(tmp_path / "new.json", new), "--markdown", tmp_path / "out" / "cmp.md")
    assert r.exit_code == 1, r.output
    table = [line for line in r.stdout.splitlines() if line.startswith("| `")]
    assert len(table) == 2
    assert table[0].startswith("| `max_tilt_deg` |") and table[0].endswith("| improved |")
    assert table[1].startswith("| `rms_position_error_m` |") and "(+10%)" in table[1]
    assert table[1].endswith("| **regressed** |")
    assert "1 regression" in r.stderr
    assert (tmp_path / "out" / "cmp.md").read_text() == r.stdout


def test_improvement_alone_exits_0(tmp_path, run_metrics):
    new = dict(run_metrics, rms_position_error_m=run_metrics["rms_position_error_m"] / 2)
    r = invoke("compare", write_json(tmp_path / "b.json", run_metrics), write_json(tmp_path / "n.json", new))
    assert r.exit_code == 0 and "| improved |" in r.stdout


@pytest.mark.parametrize("change, verdict", [
    (lambda m: m.update(status="pole_dropped"), "changed"),
    (lambda m: m.pop("max_tilt_deg"), "disappeared"),
    (lambda m: m["observer_rms_error"].pop("vb"), "disappeared"),
    (lambda m: m.update(rms_position_error_m=None), "became NaN"),  # run --json writes NaN as null
    (lambda m: m.update(end_time_s=m["end_time_s"] - 0.5), "regressed"),  # higher is better
    (lambda m: m.update(max_tilt_deg=m["max_tilt_deg"] + 1.0), "regressed"),  # lower is better
])
def test_status_change_missing_metric_nan_and_directions_regress(tmp_path, run_metrics, change, verdict):
    new = json.loads(json.dumps(run_metrics))
    change(new)
    r = invoke("compare", write_json(tmp_path / "b.json", run_metrics), write_json(tmp_path / "n.json", new))
    assert r.exit_code == 1, r.output
    assert f"| **{verdict}** |" in r.stdout


def test_nan_in_both_is_equal_and_a_new_metric_is_not_a_regression(tmp_path, run_metrics):
    base = dict(run_metrics, rms_position_error_m=None)
    new = dict(run_metrics, rms_position_error_m=None, brand_new_metric=1.0)
    r = invoke("compare", write_json(tmp_path / "b.json", base), write_json(tmp_path / "n.json", new))
    assert r.exit_code == 0, r.output
    assert "| `brand_new_metric` | — | 1 |  | new |" in r.stdout


# --------------------------------------------------------------------------- sweep tables
def test_sweep_tables_are_matched_by_point_id(tmp_path):
    base = write_csv(tmp_path / "base.csv", SWEEP)
    shuffled = write_csv(tmp_path / "same.csv", SWEEP[::-1])
    r = invoke("compare", base, shuffled)
    assert r.exit_code == 0, r.output
    new = [dict(SWEEP[0], rms_position_error_m="0.0500000001"),  # inside rtol 1e-6: unchanged
           dict(SWEEP[1], phase_lag_deg="1.5"),  # closer to zero is better, whatever the sign
           dict(SWEEP[2])]
    r = invoke("compare", base, write_csv(tmp_path / "new.csv", new))
    assert r.exit_code == 0, r.output
    assert "| `bbb` | `phase_lag_deg` | -2 | 1.5 | +3.5 (+175%) | improved |" in r.stdout
    assert sum(line.startswith("| `") for line in r.stdout.splitlines()) == 1
    new[1]["phase_lag_deg"] = "-3.5"
    new[1]["rms_position_error_m"] = "nan"
    r = invoke("compare", base, write_csv(tmp_path / "new.csv", new))
    assert r.exit_code == 1
    assert "| `bbb` | `phase_lag_deg` | -2 | -3.5 | -1.5 (-75%) | **regressed** |" in r.stdout
    assert "| `bbb` | `rms_position_error_m` | 0.06 | NaN |  | **became NaN** |" in r.stdout


def test_missing_point_regresses_new_point_does_not(tmp_path):
    base = write_csv(tmp_path / "base.csv", SWEEP)
    r = invoke("compare", base, write_csv(tmp_path / "fewer.csv", SWEEP[:2]))
    assert r.exit_code == 1 and "| `ccc` | `(point)` | present | — |  | **missing point** |" in r.stdout
    more = SWEEP + [dict(SWEEP[0], id="ddd")]
    r = invoke("compare", base, write_csv(tmp_path / "more.csv", more))
    assert r.exit_code == 0 and "| new point |" in r.stdout


def test_design_failed_status_change_regresses(tmp_path):
    new = [SWEEP[0], SWEEP[1], dict(SWEEP[2], status="completed", rms_position_error_m="0.1")]
    r = invoke("compare", write_csv(tmp_path / "b.csv", SWEEP), write_csv(tmp_path / "n.csv", new))
    assert r.exit_code == 1
    assert "| `ccc` | `status` | design_failed | completed |  | **changed** |" in r.stdout


def test_real_sweep_table_against_itself_and_a_worse_copy(tmp_path):
    from poledrone.sweep.engine import SweepOptions, run_sweep

    class Quiet:
        def start(self, **kw): pass
        def done(self, rows): pass
        def stop(self): pass

    run_sweep(short(duration=0.5), options=SweepOptions(grid=("plant.mass=0.5,0.6",), out=tmp_path / "s", workers=1),
              reporter=Quiet())
    table = tmp_path / "s" / "metrics.csv"
    assert invoke("compare", table, table).exit_code == 0
    rows = list(csv.DictReader(table.open()))
    rows[1]["control_energy"] = repr(float(rows[1]["control_energy"]) * 1.01)
    worse = tmp_path / "worse.csv"
    with open(worse, "w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    r = invoke("compare", table, worse)
    assert r.exit_code == 1 and f"| `{rows[1]['id']}` | `control_energy` |" in r.stdout
    assert "plant.mass" not in r.stdout  # swept columns are not metrics


def test_reproduce_baseline_compares_with_itself():
    baseline = ROOT / "results" / "baseline" / "metrics.csv"
    if not baseline.exists():
        pytest.skip("no committed baseline")
    r = invoke("compare", baseline, baseline)
    assert r.exit_code == 0, r.output


# --------------------------------------------------------------------------- bad input
def test_bad_input_exit_2(tmp_path, run_metrics):
    good = write_json(tmp_path / "good.json", run_metrics)
    csv_a = write_csv(tmp_path / "a.csv", SWEEP)
    csv_b = write_csv(tmp_path / "b.csv", [dict(SWEEP[0], id="zzz")])
    cases = {
        "missing": (tmp_path / "missing.json", good, "cannot read"),
        "not json": (write_json(tmp_path / "x.json", [1, 2]), good, "expected a run's metrics"),
        "broken json": (tmp_path / "broken.json", good, "not valid JSON"),
        "empty": (tmp_path / "empty.csv", csv_a, "empty file"),
        "no id column": (tmp_path / "noid.csv", csv_a, "no 'id' column"),
        "no common rows": (csv_a, csv_b, "no row in common"),
        "json vs csv": (good, csv_a, "cannot compare"),
    }
    (tmp_path / "broken.json").write_text("{\"status\": ")
    (tmp_path / "empty.csv").write_text("")
    (tmp_path / "noid.csv").write_text("a,b\n1,2\n")
    for name, (base, new, words) in cases.items():
        r = invoke("compare", base, new)
        assert r.exit_code == 2, (name, r.output)
        assert words in r.stderr, (name, r.stderr)


@pytest.mark.parametrize("text, words", [
    ("metrics:\n  rms_position_error_m: {rtol: -1}\n", "must be a number >= 0"),
    ("metrics:\n  rms_position_error_m: {direction: sideways}\n", "must be one of"),
    ("metrics:\n  rms_position_error_m: {tol: 1}\n", "unknown key"),
    ("thresholds: {}\n", "unknown key"),
    ("metrics: [1, 2\n", "not valid YAML"),
])
def test_bad_tolerances_file_exit_2(tmp_path, run_metrics, text, words):
    base = write_json(tmp_path / "b.json", run_metrics)
    tol = tmp_path / "tol.yaml"
    tol.write_text(text)
    r = invoke("compare", base, base, "--tolerances", tol)
    assert r.exit_code == 2 and words in r.stderr, r.output
    assert invoke("compare", base, base, "--tolerances", tmp_path / "none.yaml").exit_code == 2


# --------------------------------------------------------------------------- tolerances
def test_tolerances_file_overrides_the_packaged_defaults(tmp_path, run_metrics):
    new = dict(run_metrics, rms_position_error_m=run_metrics["rms_position_error_m"] * 1.05,
               max_tilt_deg=run_metrics["max_tilt_deg"] * 1.05)
    base, newp = write_json(tmp_path / "b.json", run_metrics), write_json(tmp_path / "n.json", new)
    assert invoke("compare", base, newp).exit_code == 1
    tol = tmp_path / "tol.yaml"
    tol.write_text("default: {rtol: 0.1}\n")  # the packaged max_*_deg entries set only atol: rtol comes from here
    r = invoke("compare", base, newp, "--tolerances", tol)
    assert r.exit_code == 0, r.output
    assert f"tolerances: packaged defaults + {tol}" in r.stdout
    tol.write_text("metrics:\n  'rms_*': {rtol: 0.1}\n")
    r = invoke("compare", base, newp, "--tolerances", tol)
    assert r.exit_code == 1 and "`max_tilt_deg`" in r.stdout and "`rms_position_error_m`" not in r.stdout
    tol.write_text("metrics:\n  max_tilt_deg: {direction: higher}\n  rms_position_error_m: {rtol: 0.1}\n")
    r = invoke("compare", base, newp, "--tolerances", tol)
    assert r.exit_code == 0 and "| improved |" in r.stdout
    t = load_tolerances(tol)
    assert t.for_metric("max_tilt_deg").atol == 1e-6  # merged over the packaged entry


def test_packaged_tolerances_cover_every_metric():
    t = load_tolerances()
    names = [f.name for f in fields(Metrics) if f.name != "observer_rms_error"]
    names += [f"observer_rms_error.{s}" for s in OBSERVED]
    for name in names:
        tol = t.for_metric(name)
        assert tol.direction in DIRECTIONS and tol.atol >= 0 and tol.rtol >= 0 and math.isfinite(tol.atol)
    assert t.for_metric("status").direction == "equal"
    assert t.for_metric("end_time_s").direction == "higher"
    assert t.for_metric("phase_lag_deg").direction == "closer_to_zero"
    assert t.for_metric("observer_rms_error.va").atol == 1e-12
    assert t.for_metric("rms_position_error_m") == t.for_metric("some_future_metric")  # the default


def test_compare_files_api(tmp_path, run_metrics):
    p = write_json(tmp_path / "b.json", run_metrics)
    result = compare_files(p, p)
    assert not result.regressed and result.points == 1 and all(e.verdict == "ok" for e in result.entries)
    assert {e.metric for e in result.entries} >= {"status", "observer_rms_error.va"}


def test_infinities_equal_only_themselves(tmp_path, run_metrics):
    base = dict(run_metrics, max_abs_torque_Nm=1.0)
    for bad in (math.inf, -math.inf):
        # json.dumps writes Infinity, which json.loads reads back: a run that blew up to inf
        b = write_json(tmp_path / "b.json", dict(base, max_abs_torque_Nm=bad))
        n = write_json(tmp_path / "n.json", base)
        for first, second in ((b, n), (n, b)):
            r = invoke("compare", first, second)
            assert r.exit_code == 1 and "| `max_abs_torque_Nm` |" in r.stdout and "**changed**" in r.stdout
    b = write_json(tmp_path / "b.json", dict(base, max_abs_torque_Nm=math.inf))
    n = write_json(tmp_path / "n.json", dict(base, max_abs_torque_Nm=-math.inf))
    assert invoke("compare", b, n).exit_code == 1


def test_user_pattern_wins_over_a_packaged_exact_entry(tmp_path):
    tol = tmp_path / "tol.yaml"
    tol.write_text("metrics:\n  'max_*': {atol: 1.0}\n  max_abs_roll_deg: {rtol: 0.5}\n")
    t = load_tolerances(tol)
    roll = t.for_metric("max_abs_roll_deg")
    assert roll.atol == 1.0 and roll.rtol == 0.5
    assert t.for_metric("max_tilt_deg").atol == 1.0
    assert load_tolerances(None).for_metric("max_abs_roll_deg").atol == 1e-6


def test_duplicate_ids_are_bad_input(tmp_path):
    rows = SWEEP + [dict(SWEEP[0], rms_position_error_m="0.5")]
    base = write_csv(tmp_path / "b.csv", SWEEP)
    r = invoke("compare", base, write_csv(tmp_path / "n.csv", rows))
    assert r.exit_code == 2 and "duplicate id 'aaa'" in r.stderr


def test_null_status_on_both_sides_is_equal(tmp_path, run_metrics):
    data = dict(run_metrics, status=None)
    b, n = write_json(tmp_path / "b.json", data), write_json(tmp_path / "n.json", data)
    assert invoke("compare", b, n).exit_code == 0


def test_mean_radius_is_reported_not_judged(tmp_path):
    circle = short(duration=1.0)
    m = json.loads(json.dumps(run_experiment(circle, write=False).metrics.as_dict()))
    better = dict(m, mean_radius_m=m["mean_radius_m"] * 1.1, radius_error_pct=m["radius_error_pct"] * 0.5)
    r = invoke("compare", write_json(tmp_path / "b.json", m), write_json(tmp_path / "n.json", better))
    assert r.exit_code == 0, r.output
    assert "`mean_radius_m`" in r.stdout and "`radius_error_pct`" in r.stdout and "improved" in r.stdout


def test_tolerances_file_reads_numbers_as_configs_do(tmp_path, run_metrics):
    """``rtol: 1e-3`` (no dot) is a number, as in a config; a duplicate key is refused, not last-wins."""
    tol = tmp_path / "tol.yaml"
    tol.write_text("default: {rtol: 1e-3}\nmetrics:\n  rms_position_error_m: {atol: 2e-9}\n")
    t = load_tolerances(tol)
    assert t.for_metric("max_tilt_deg").rtol == 1e-3
    assert t.for_metric("rms_position_error_m").atol == 2e-9
    base = write_json(tmp_path / "b.json", run_metrics)
    tol.write_text("metrics:\n  rms_position_error_m: {rtol: 0.1}\n  rms_position_error_m: {rtol: 0.2}\n")
    r = invoke("compare", base, base, "--tolerances", tol)
    assert r.exit_code == 2, r.output
    assert f"{tol}:3: metrics.rms_position_error_m: duplicate key (first at line 2)" in r.stderr, r.stderr
