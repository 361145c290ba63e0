"""The CLI through typer's CliRunner: outputs, exit codes, one line per problem, no tracebacks."""

from __future__ import annotations

import json
import os

import h5py
import pytest
import yaml
from typer.testing import CliRunner

from conftest import CONFIGS
from poledrone.cli import app

runner = CliRunner()


def invoke(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output
    return result


def test_design_json_reports_the_25_state_design():
    r = invoke("design", CONFIGS / "circle.yaml", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["controllability"]["augmented"]["rank"] == 25 and d["controllability"]["augmented"]["n"] == 25
    assert d["controllability"]["plant"] == {**d["controllability"]["plant"], "rank": 16, "n": 16}
    assert d["controllability"]["augmented"]["margin"] > 1e-8
    assert len(d["closed_loop_poles"]) == 25 and all(re < 0 for re, _ in d["closed_loop_poles"])
    reals = [re for re, _ in d["closed_loop_poles"]]
    assert reals == sorted(reals, reverse=True)  # slowest first
    assert len(d["gain"]) == 4 and len(d["gain"][0]) == 25
    assert len(d["augmented_states"]) == 25 and d["augmented_states"][16] == "x_res1"
    assert "observer_gain" not in d


def test_design_json_with_observer():
    r = invoke("design", CONFIGS / "observer_fast.yaml", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["observability"]["rank"] == 4 and d["observability"]["n"] == 4
    assert sorted(re for re, _ in d["observer_poles"]) == pytest.approx([-120, -50, -20, -10], rel=1e-8)
    assert len(d["observer_gain"]) == 4 and len(d["observer_gain"][0]) == 2


def test_design_human_output():
    r = invoke("design", CONFIGS / "observer_slow.yaml")
    assert r.exit_code == 0
    assert "rank 25 of 25" in r.stdout and "slowest first" in r.stdout and "observer gain H" in r.stdout


def test_set_reaches_a_default_field(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("reference: {kind: circle}\n")
    r = invoke("validate", cfg, "--show", "--set", "controller.state_weights.x.resonator.gain=800")
    assert r.exit_code == 0, r.output
    shown = yaml.safe_load(r.stdout)
    assert shown["controller"]["state_weights"]["x"] == {"resonator": {"gain": 800.0, "omega": 3.0}}
    assert shown["name"] == "c"


def test_validate_ok_line():
    r = invoke("validate", CONFIGS / "setpoint.yaml")
    assert r.exit_code == 0 and "ok" in r.stdout


@pytest.mark.parametrize("text, key", [
    ("plant:\n  mass: -1.0\n", "plant.mass"),
    ("simulation:\n  dt: 0\n", "simulation.dt"),
    ("plant:\n  mass: '1'\n", "plant.mass"),
    ("plant:\n  gravity: .nan\n", "plant.gravity"),
    ("foo: 1\n", "foo"),
    ("observer:\n  poles: [-1, -2, 3, -4]\n", "observer.poles"),
    ("reference:\n  kind: circle\n  radius: 0\n", "reference.radius"),
    ("plant:\n  mass: 1\n  mass: 2\n", "plant.mass"),
])
def test_bad_config_exit_2_one_line_naming_the_key(tmp_path, text, key):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    for command in ("design", "validate", "run"):
        r = invoke(command, cfg)
        assert r.exit_code == 2, (command, r.output)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1, lines
        assert lines[0].startswith(f"{cfg}:") and f": {key}: " in lines[0]


def test_yaml_syntax_error_names_line_and_column(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("plant:\n  mass: [1, 2\n")
    r = invoke("design", cfg)
    assert r.exit_code == 2
    assert r.stderr.startswith(f"{cfg}:") and "YAML syntax error" in r.stderr


def test_usage_errors_exit_2(tmp_path):
    assert invoke("design").exit_code == 2
    assert invoke("design", CONFIGS / "circle.yaml", "--bogus").exit_code == 2
    assert invoke("design", tmp_path / "missing.yaml").exit_code == 2
    r = invoke("design", CONFIGS / "circle.yaml", "--set", "plant.mass")
    assert r.exit_code == 2 and r.stderr.startswith("--set plant.mass")


def test_failed_design_exit_1_says_why():
    r = invoke("design", CONFIGS / "circle.yaml", "--set", "controller.input_weights.thrust=0")
    assert r.exit_code == 1
    assert r.stderr.strip().startswith("error: design failed: R_a is not positive definite")
    r = invoke("run", CONFIGS / "circle.yaml", "--set", "controller.state_weights.x=0",
               "--set", "controller.state_weights.y=0")
    assert r.exit_code == 1 and "not detectable" in r.stderr


def test_run_writes_file_and_prints_json(tmp_path):
    out = tmp_path / "c.h5"
    r = invoke("run", CONFIGS / "circle.yaml", "--out", out, "--json", "--set", "simulation.duration=1.5")
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)
    assert m["status"] == "completed" and m["end_time_s"] == 1.5 and "phase_lag_deg" in m
    with h5py.File(out) as f:
        assert f.attrs["status"] == "completed" and f["traces/x"].shape == (1501,)


def test_run_human_table_and_default_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = invoke("run", CONFIGS / "setpoint.yaml", "--set", "simulation.duration=1")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "results/runs/setpoint.h5").exists()
    assert "settling_time_s" in r.stdout and "completed" in r.stdout


def test_run_that_drops_the_pole_exits_1_and_still_writes(tmp_path):
    out = tmp_path / "drop.h5"
    r = invoke("run", CONFIGS / "circle.yaml", "--out", out, "--json",
               "--set", "simulation.duration=3", "--set", "simulation.pole_limit_deg=2")
    assert r.exit_code == 1
    assert json.loads(r.stdout)["status"] == "pole_dropped"
    assert r.stderr.strip().startswith("error: run pole_dropped")
    with h5py.File(out) as f:
        assert f.attrs["status"] == "pole_dropped"


def test_lqr_run_reports_substeps(tmp_path):
    r = invoke("run", CONFIGS / "lqr_circle.yaml", "--out", tmp_path / "l.h5", "--set", "simulation.duration=0.5")
    assert r.exit_code == 0, r.output
    assert "substeps" in r.stdout


def test_every_shipped_config_validates():
    for path in sorted(CONFIGS.glob("*.yaml")):
        r = invoke("validate", path)
        assert r.exit_code == 0, (path, r.output)


def test_unusable_output_paths_exit_2_with_one_line(tmp_path):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    r = invoke("run", CONFIGS / "setpoint.yaml", "--out", a_file / "run.h5", "--set", "simulation.duration=0.1")
    assert r.exit_code == 2 and r.stderr.startswith("error: ") and len(r.stderr.strip().splitlines()) == 1
    base = tmp_path / "m.json"
    base.write_text('{"status": "completed", "max_tilt_deg": 1.0}')
    r = invoke("compare", base, base, "--markdown", tmp_path)
    assert r.exit_code == 2 and "Is a directory" in r.stderr


@pytest.mark.skipif(not (os.path.exists("/dev/full") and os.path.isdir("/proc/self")), reason="Linux devices")
def test_a_path_that_cannot_be_written_is_one_error_line_not_an_internal_error(tmp_path):
    """A full disk or a folder where no file can be made is the user's environment, not a bug."""
    table = tmp_path / "m.csv"
    table.write_text("id,rms_position_error_m,status,error\na,1.0,completed,\n")
    r = runner.invoke(app, ["compare", str(table), str(table), "--markdown", "/proc/no_such.md"])
    assert r.exit_code == 2 and "internal error" not in r.stderr, r.stderr
    assert r.stderr.strip() == "error: /proc/no_such.md: No such file or directory", r.stderr
    r = runner.invoke(app, ["compare", str(table), str(table), "--markdown", "/dev/full"])
    assert r.exit_code == 1 and r.stderr.strip() == "error: No space left on device", r.stderr


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="Linux /proc")
def test_an_out_path_that_cannot_be_made_is_named_not_its_temporary_file():
    """The error line names the path the user gave, not the hidden temporary file beside it."""
    r = invoke("run", CONFIGS / "setpoint.yaml", "--out", "/proc/no_such.h5", "--set", "simulation.duration=0.1")
    assert r.exit_code == 2, r.stderr
    assert r.stderr.strip() == "error: /proc/no_such.h5: No such file or directory", r.stderr


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="Linux /dev/full")
def test_an_hdf5_write_error_is_one_line():
    """h5py's message of a failed write holds a newline (a ctime inside it): still one line, exit 1."""
    import typer

    from poledrone.cli_errors import guarded

    small = typer.Typer()

    @small.command()
    @guarded
    def write() -> None:
        h5py.File("/dev/full", "w")

    r = runner.invoke(small, [])
    assert r.exit_code == 1, r.stderr
    assert len(r.stderr.splitlines()) == 1 and "No space left on device" in r.stderr, r.stderr


def test_a_full_disk_is_exit_1_even_where_the_file_is_made(tmp_path, monkeypatch):
    """README: a write the system refuses (a full disk) exits 1, a path that cannot be used 2: the errno
    decides, not whether the error names a file (making the run file's temporary one names it)."""
    import errno
    import tempfile

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(kwargs.get("dir", "")))

    monkeypatch.setattr(tempfile, "mkstemp", full)
    out = tmp_path / "a.h5"
    r = invoke("run", CONFIGS / "setpoint.yaml", "--out", out, "--set", "simulation.duration=0.1")
    assert r.exit_code == 1, r.stderr
    assert r.stderr.strip() == f"error: {out}: No space left on device", r.stderr
