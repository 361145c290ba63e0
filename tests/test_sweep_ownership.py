"""A sweep folder is owned by one sweep; workers die with their sweep; every row says why it stopped."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from typer.testing import CliRunner

from conftest import CONFIGS, short
from poledrone.cli import app
from poledrone.config.loader import load_config
from poledrone.results.table import read_rows
from poledrone.sweep.engine import SweepOptions, run_sweep
from poledrone.sweep.folder import owned_folder

GAIN_X = "controller.state_weights.x.resonator.gain"
runner = CliRunner()


class Quiet:
    def start(self, **kw): pass
    def done(self, rows): pass
    def stop(self): pass


def _sweep_process(out: Path, *, workers: int, points: int = 40, duration: float = 1.0) -> subprocess.Popen:
    args = [sys.executable, "-m", "poledrone", "sweep", str(CONFIGS / "circle.yaml"),
            "--grid", f"{GAIN_X}=linspace(200, 800, {points})", "--set", f"simulation.duration={duration}",
            "--workers", str(workers), "--batch-size", "1", "--out", str(out)]
    return subprocess.Popen(args, cwd=out.parent, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_rows(proc: subprocess.Popen, path: Path, *, lines: int = 2, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and path.read_text().count("\n") >= lines:
            return
        time.sleep(0.02)


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def _wait_dead(pids: list[int], timeout: float = 20.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


def test_a_second_sweep_into_a_busy_folder_is_refused_and_a_killed_owner_does_not_block_resume(tmp_path):
    out = tmp_path / "s"
    grid = f"{GAIN_X}=linspace(200, 800, 400)"
    first = _sweep_process(out, workers=1, points=400, duration=15.0)  # ~20 s: still running when the second starts
    try:
        _wait_for_rows(first, out / "metrics.csv")
        assert first.poll() is None, first.communicate()
        second = subprocess.run([sys.executable, "-m", "poledrone", "sweep", str(CONFIGS / "circle.yaml"),
                                 "--grid", grid, "--workers", "1", "--out", str(out)],
                                capture_output=True, text=True, timeout=120)
        assert first.poll() is None
        assert second.returncode == 2, (second.stdout, second.stderr)
        assert second.stderr.strip().splitlines() == [
            f"{out} is in use by another sweep (pid {first.pid}): wait for it to end, or choose another --out"]
        first.kill()  # SIGKILL: the lock dies with the process
        first.communicate(timeout=60)
    finally:
        if first.poll() is None:
            first.kill()
            first.communicate()
    _, rows = read_rows(out / "metrics.csv")
    ids = [r["id"] for r in rows]
    assert 1 <= len(ids) < 400 and len(ids) == len(set(ids))
    config = load_config(CONFIGS / "circle.yaml")
    outcome = run_sweep(config, options=SweepOptions(grid=(f"{GAIN_X}=200",), out=out, workers=1, resume=True),
                        reporter=Quiet())
    assert (outcome.ran, outcome.skipped) == (0, 1)


def test_a_held_folder_refuses_the_cli_sweep_with_exit_2(tmp_path):
    out = tmp_path / "s"
    with owned_folder(out):
        r = runner.invoke(app, ["sweep", str(CONFIGS / "circle.yaml"), "--grid", "plant.mass=0.5,0.6",
                                "--set", "simulation.duration=0.2", "--workers", "1", "--out", str(out)])
        assert r.exit_code == 2 and "is in use by another sweep" in r.stderr, r.output
        assert not (out / "metrics.csv").exists()
    r = runner.invoke(app, ["sweep", str(CONFIGS / "circle.yaml"), "--grid", "plant.mass=0.5,0.6",
                            "--set", "simulation.duration=0.2", "--workers", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output


def test_a_refused_sweep_leaves_no_folder_behind(tmp_path):
    r = runner.invoke(app, ["sweep", str(CONFIGS / "circle.yaml"), "--grid", "plant.mass=0.5", "--resume",
                            "--out", str(tmp_path / "new")])
    assert r.exit_code == 2 and not (tmp_path / "new").exists(), r.output


def test_pool_workers_die_with_a_sigkilled_sweep(tmp_path):
    out = tmp_path / "s"
    proc = _sweep_process(out, workers=2, duration=2.0)
    try:
        _wait_for_rows(proc, out / "metrics.csv")
        workers = _children(proc.pid)
        assert len(workers) >= 2, "no pool workers found"
        proc.kill()
        proc.communicate(timeout=60)
        assert _wait_dead(workers) == []
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_sigterm_stops_a_sweep_like_ctrl_c(tmp_path):
    out = tmp_path / "s"
    proc = _sweep_process(out, workers=2, duration=2.0)
    try:
        _wait_for_rows(proc, out / "metrics.csv")
        workers = _children(proc.pid)
        proc.terminate()
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, (stdout, stderr)
    assert stderr.startswith("interrupted: ") and "run the same command again to resume" in stderr
    assert _wait_dead(workers) == []
    _, rows = read_rows(out / "metrics.csv")
    assert 1 <= len(rows) < 40 and not list(out.glob("*.tmp"))


def test_stopped_runs_say_why_in_the_error_column(tmp_path):
    run_sweep(short(duration=0.5), options=SweepOptions(grid=("simulation.pole_limit_deg=0.01,60",), out=tmp_path,
                                                        workers=1, save_traces="none"), reporter=Quiet())
    _, rows = read_rows(tmp_path / "metrics.csv")
    by_status = {r["status"]: r for r in rows}
    assert set(by_status) == {"pole_dropped", "completed"}
    assert by_status["pole_dropped"]["error"].startswith("pole dropped past 0.01 deg at t = ")
    assert by_status["completed"]["error"] == ""


def test_sweep_yaml_has_the_tables_mode(tmp_path):
    old = os.umask(0o022)
    try:
        run_sweep(short(duration=0.2), options=SweepOptions(grid=("plant.mass=0.5",), out=tmp_path, workers=1),
                  reporter=Quiet())
    finally:
        os.umask(old)
    mode = lambda name: (tmp_path / name).stat().st_mode & 0o777  # noqa: E731
    assert mode("sweep.yaml") == mode("metrics.csv") == 0o644


def test_a_sweep_removes_the_dead_temporary_trace_files_of_a_killed_one(tmp_path):
    from poledrone.results import atomic

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)  # a process that has ended
    out = tmp_path / "s"
    out.mkdir()
    stale = out / f".abc.h5.{atomic._HOST}-{pid}.x1y2.tmp"
    foreign = out / f".abc.h5.otherhost-{pid}.x1y2.tmp"  # another machine's file on a shared folder
    old_style = out / ".abc.h5.x1y2.tmp"  # no process named: cannot be proven dead
    for p in (stale, foreign, old_style):
        p.touch()
    run_sweep(short(duration=0.2), options=SweepOptions(grid=("plant.mass=0.5",), out=out, workers=1),
              reporter=Quiet())
    assert not stale.exists() and foreign.exists() and old_style.exists()


def test_sweep_options_are_checked_once_and_frozen():
    import dataclasses

    import pytest

    from poledrone.config.loader import ConfigError

    with pytest.raises(ConfigError) as err:
        SweepOptions(workers=0, batch_size=0, save_traces="some")
    assert err.value.problems == ["--save-traces must be one of none, failed, all (got 'some')",
                                  "--workers must be >= 1 (got 0)", "--batch-size must be >= 1 (got 0)"]
    options = SweepOptions(grid=["plant.mass=0.5"], out="x")
    assert options.grid == ("plant.mass=0.5",) and options.out == Path("x")
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.workers = 2
