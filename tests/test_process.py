"""Exit codes and signals of a command as a process: closed stdout, Ctrl-C, SIGTERM, kill -9, --version."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import CONFIGS, ROOT
from poledrone import __version__

FAILING = ["--set", "simulation.pole_limit_deg=0.01", "--set", "simulation.duration=0.5"]
# a run whose HDF5 writing takes a while, so that a signal can land inside it; touches FLAG when inside
SLOW_WRITE = """
import sys, time
from pathlib import Path
import poledrone.results.runfile as runfile
flag, pause = Path(sys.argv[1]), float(sys.argv[2])
original = runfile._write
def slow(f, **kw):
    original(f, **kw)
    flag.touch()
    time.sleep(pause)
runfile._write = slow
sys.argv = ["poledrone", *sys.argv[3:]]
from poledrone.cli import main
main()
"""


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT / "src"), "MPLBACKEND": "Agg"}


def _closed_stdout_run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """Run ``poledrone ARGS`` with a stdout whose reader has already left (every write: EPIPE)."""
    r, w = os.pipe()
    os.close(r)
    try:
        proc = subprocess.run([sys.executable, "-m", "poledrone", *args], stdout=w, stderr=subprocess.PIPE,
                              text=True, cwd=cwd, env=_env(), timeout=300)
    finally:
        os.close(w)
    return proc


def test_failed_run_exits_1_with_its_error_line_when_stdout_is_closed(tmp_path):
    proc = _closed_stdout_run(["run", str(CONFIGS / "circle.yaml"), *FAILING, "--out", str(tmp_path / "r.h5")],
                              tmp_path)
    assert proc.returncode == 1, proc.stderr
    from poledrone.sim.numba_cache import COMPILE_MESSAGE

    lines = [line for line in proc.stderr.splitlines() if line != COMPILE_MESSAGE]  # a cold cache says so first
    assert lines == ["error: run pole_dropped: pole dropped past 0.01 deg at t = 0.082 s"]


def test_regression_exits_1_when_stdout_is_closed(tmp_path):
    base, new = tmp_path / "base.json", tmp_path / "new.json"
    base.write_text(json.dumps({"status": "completed", "rms_position_error_m": 0.01}))
    new.write_text(json.dumps({"status": "completed", "rms_position_error_m": 0.02}))
    proc = _closed_stdout_run(["compare", str(base), str(new)], tmp_path)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.splitlines() == [f"error: 1 regression(s) against {base}"]


def test_shell_pipeline_with_pipefail_sees_the_failure(tmp_path):
    cmd = (f"set -o pipefail; '{sys.executable}' -m poledrone run '{CONFIGS / 'circle.yaml'}' {' '.join(FAILING)} "
           f"--out '{tmp_path / 'r.h5'}' | true")
    proc = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, cwd=tmp_path, env=_env(), timeout=300)
    assert proc.returncode == 1 and "error: run pole_dropped" in proc.stderr, proc.stderr


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_a_signal_while_the_run_file_is_written_exits_130_and_leaves_no_file(tmp_path, signum):
    flag, out = tmp_path / "writing", tmp_path / "runs" / "r.h5"
    proc = subprocess.Popen([sys.executable, "-c", SLOW_WRITE, str(flag), "1.0", "run", str(CONFIGS / "circle.yaml"),
                             "--set", "simulation.duration=0.5", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=_env())
    try:
        deadline = time.monotonic() + 120
        while not flag.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert flag.exists(), proc.communicate()
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, (stdout, stderr)
    assert stderr.splitlines() == ["interrupted"] and "completed" not in stdout
    assert list(out.parent.iterdir()) == []  # neither the run file nor a temporary one


def test_a_later_run_removes_the_temporary_file_of_a_killed_one(tmp_path):
    flag, out = tmp_path / "writing", tmp_path / "runs" / "r.h5"
    proc = subprocess.Popen([sys.executable, "-c", SLOW_WRITE, str(flag), "60", "run", str(CONFIGS / "circle.yaml"),
                             "--set", "simulation.duration=0.5", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path, env=_env())
    try:
        deadline = time.monotonic() + 120
        while not flag.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        proc.kill()  # kill -9: nothing can clean up
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    left = [p.name for p in out.parent.iterdir()]
    assert len(left) == 1 and left[0].startswith(".r.h5.") and left[0].endswith(f"-{proc.pid}.{left[0].split('.')[-2]}.tmp")
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:  # a temporary file of a live process is never touched
        busy = out.parent / f".other.h5.{left[0].split('.')[3].rsplit('-', 1)[0]}-{live.pid}.abcd.tmp"
        busy.touch()
        again = subprocess.run([sys.executable, "-m", "poledrone", "run", str(CONFIGS / "circle.yaml"),
                                "--set", "simulation.duration=0.5", "--out", str(out)],
                               capture_output=True, text=True, cwd=tmp_path, env=_env(), timeout=300)
    finally:
        live.kill()
        live.communicate()
    assert again.returncode == 0, again.stderr
    assert sorted(p.name for p in out.parent.iterdir()) == sorted([busy.name, "r.h5"])


def test_version():
    proc = subprocess.run([sys.executable, "-m", "poledrone", "--version"], capture_output=True, text=True,
                          env=_env(), timeout=120)
    assert proc.returncode == 0 and proc.stdout == f"poledrone {__version__}\n"


def test_status_line_says_the_status_once(tmp_path):
    from typer.testing import CliRunner

    from poledrone.cli import app

    r = CliRunner().invoke(app, ["run", str(CONFIGS / "circle.yaml"), "--set", "simulation.duration=0.5",
                                 "--out", str(tmp_path / "r.h5")])
    assert r.exit_code == 0 and r.stdout.splitlines()[0] == "circle: completed 0.5 s", r.output
    r = CliRunner().invoke(app, ["run", str(CONFIGS / "circle.yaml"), *FAILING, "--out", str(tmp_path / "f.h5")])
    assert r.exit_code == 1 and r.stdout.splitlines()[0] == "circle: pole dropped past 0.01 deg at t = 0.082 s"


def test_out_pointing_at_a_folder_names_the_folder(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    import poledrone.experiment as experiment
    from poledrone.cli import app

    flown = []
    original = experiment.simulate
    monkeypatch.setattr(experiment, "simulate", lambda *a, **k: flown.append(1) or original(*a, **k))
    r = CliRunner().invoke(app, ["run", str(CONFIGS / "circle.yaml"), "--set", "simulation.duration=0.5",
                                 "--out", str(tmp_path)])
    assert r.exit_code == 2
    assert r.stderr.splitlines() == [f"error: {tmp_path}: is a folder: give the run file's path (e.g. DIR/NAME.h5)"]
    assert flown == []  # said before the run (a cold first run compiles for seconds first)


SWALLOWED = """
import signal, sys
import poledrone.experiment as experiment
original = experiment.simulate
def simulate(*args, **kw):  # a Ctrl-C that lands in third-party cleanup code, which swallows it
    try:
        signal.raise_signal(signal.SIGINT)
    except KeyboardInterrupt:
        pass
    return original(*args, **kw)
experiment.simulate = simulate
sys.argv = ["poledrone", *sys.argv[1:]]
from poledrone.cli import main
main()
"""


# A Ctrl-C landing in a ctypes callback (llvmlite calls one per module numba compiles): Python
# cannot raise it there and reports it on stderr ("Exception ignored on calling ctypes callback").
IN_CALLBACK = SWALLOWED.replace("""    try:
        signal.raise_signal(signal.SIGINT)
    except KeyboardInterrupt:
        pass""", """    import ctypes
    ctypes.CFUNCTYPE(None)(lambda: signal.raise_signal(signal.SIGINT))()""")


@pytest.mark.parametrize("script", [SWALLOWED, IN_CALLBACK], ids=["swallowed", "in_a_ctypes_callback"])
def test_a_ctrl_c_swallowed_by_a_library_still_interrupts_the_run(tmp_path, script):
    out = tmp_path / "runs" / "r.h5"
    proc = subprocess.run([sys.executable, "-c", script, "run", str(CONFIGS / "circle.yaml"),
                           "--set", "simulation.duration=0.5", "--out", str(out)],
                          capture_output=True, text=True, cwd=tmp_path, env=_env(), timeout=300)
    assert proc.returncode == 130, (proc.stdout, proc.stderr)
    assert proc.stderr.splitlines() == ["interrupted"] and not out.exists()
    assert list(out.parent.iterdir()) == []
