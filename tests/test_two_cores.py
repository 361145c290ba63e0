"""The cold integrator's compilation split over two processes (poledrone.sim.two_cores)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import types

import numba
import numpy as np
import pytest

from conftest import ROOT
from poledrone.sim import kernel, two_cores

# A cold process: a traced run, then the same run without traces (a second signature of the
# integrator, the one sweeps compile).  It reports what this process compiled itself, the splits,
# and the tally of each run, for comparison with the same runs here (from the warm cache).
COLD = """
import json, os, sys, time
import numba
import numpy as np
from numba.core import event
from poledrone.config.loader import config_from_dict
from poledrone.control.design import design
from poledrone.sim import jit, kernel
from poledrone.sim.simulate import prepare, simulate_prepared

compiled = []
class Record(event.Listener):  # registered after poledrone's listeners: sees the level they set
    def on_start(self, ev):
        compiled.append(ev.data["dispatcher"].py_func.__name__)
        with open(sys.argv[2], "a") as f:  # this process's and the child's compilations, at their level
            f.write(json.dumps([os.getpid(), ev.data["dispatcher"].py_func.__module__, compiled[-1],
                                int(numba.config.OPT)]) + "\\n")
    def on_end(self, ev):
        pass
event.register("numba:compile", Record())

config = config_from_dict(json.loads(sys.argv[1]))
run = prepare(config, design(config))
out = {"sums": [], "splits": [], "compiled": [], "pid": os.getpid()}
for traces in (True, False):  # the first compilation came with prepare's stability check
    result, = simulate_prepared([run], traces=traces)
    out["sums"].append(result.tally.sums.tolist())
    split = jit.TWO_CORES.last
    out["splits"].append([split.function, split.forked, split.child_ok])
    out["compiled"].append(list(compiled))
    compiled.clear()
    if traces:  # one signature of each planned callee: the plan's types are integrate's
        ahead, here = kernel.first_calls(kernel.integrate.signatures[0])
        out["overloads"] = {d.py_func.__name__: [len(d.overloads), tuple(sig) in d.overloads]
                            for d, sig in (*ahead, *here)}
print(json.dumps(out))
"""
CONFIG = {"name": "cold", "simulation": {"duration": 0.5}}


@pytest.mark.skipif(sys.platform != "linux", reason="the split forks: Linux only")
def test_a_cold_integrator_compiles_its_evaluation_in_a_child_and_flies_the_same(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"),
           "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    levels = tmp_path / "levels.jsonl"
    proc = subprocess.run([sys.executable, "-c", COLD, json.dumps(CONFIG), str(levels)], capture_output=True, text=True,
                          env=env, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.splitlines()[-1])
    traced, untraced = out["compiled"]
    # the first compilation forked, and its child compiled the evaluation: this process loaded it
    assert out["splits"][0] == ["integrate", True, True]
    assert "integrate" in traced and "evaluate" not in traced and "noise_at" not in traced
    # the child compiled it at the kernels' level, as this process compiled the rest
    seen = [json.loads(line) for line in levels.read_text().splitlines()]
    children = {pid for pid, _, name, _ in seen if name == "evaluate"}
    assert len(children) == 1 and out["pid"] not in children
    assert {pid for pid, *_ in seen} == children | {out["pid"]}
    if not os.environ.get("NUMBA_OPT"):
        assert {level for _, module, _, level in seen if module.startswith("poledrone.")} == {2}, seen
    # the plan's types are the ones integrate calls with: no callee of the plan compiled twice
    assert len(out["overloads"]) == 6
    for name, (count, planned) in out["overloads"].items():
        assert count == 1 and planned, (name, count, planned)
    for name in ("tally_lane", "check_and_log", "step_filters", "rhs_lanes"):
        assert traced.count(name) == 1, (name, traced)
    # the child's evaluation calls the plant with the plan's types: it found this process's (or
    # compiled the same signature), so the cache holds one plant (the plan's, checked above)
    assert len(list((tmp_path / "numba").rglob("pole.rhs_lanes-*.nbc"))) == 1
    # the integrator without logs: the evaluation is the same one, so nothing to fork
    assert out["splits"][1] == ["integrate", False, False]
    assert "evaluate" not in untraced and untraced.count("check_and_log") == 1
    # the child's compiled code flies as this process's (the warm cache) does, bit for bit
    from poledrone.config.loader import config_from_dict
    from poledrone.control.design import design
    from poledrone.sim.simulate import prepare, simulate_prepared
    config = config_from_dict(CONFIG)
    run = prepare(config, design(config))
    for traces, sums in zip((True, False), out["sums"]):
        result, = simulate_prepared([run], traces=traces)
        np.testing.assert_array_equal(np.asarray(sums), result.tally.sums)


# --------------------------------------------------------------------------- the listener alone
@numba.njit(cache=False)
def _double(x):
    return 2.0 * x


class _Job:
    """A stand-in for a dispatcher: its compile runs ``action`` (in the child or here)."""

    def __init__(self, action):
        self.action, self.overloads = action, {}

    def compile(self, sig):
        self.action()


def _event(dispatcher, args=(numba.float64,)):
    return types.SimpleNamespace(data={"dispatcher": dispatcher, "args": args})


def test_other_functions_and_a_second_start_are_left_alone():
    listener = two_cores.TwoCoreCompile()
    calls = []
    listener.watch(_double, plan=lambda args: calls.append(args) or ((), ()))
    listener.on_start(_event(kernel.tally_lane))
    assert calls == [] and listener.last is None
    listener.on_start(_event(_double))
    listener.on_start(_event(_double))  # the same signature again: planned once
    assert calls == [(numba.float64,)]
    assert listener.last == two_cores.Split(function="_double", forked=False, child_ok=False,
                                            here_s=listener.last.here_s, waited_s=listener.last.waited_s)


def test_a_plan_that_fails_changes_nothing():
    listener = two_cores.TwoCoreCompile()
    listener.watch(_double, plan=lambda args: 1 / 0)
    listener.on_start(_event(_double))
    assert listener.last is None
    assert _double(1.5) == 3.0


@pytest.mark.skipif(sys.platform != "linux", reason="the split forks: Linux only")
def test_a_failing_child_and_a_failing_job_here_leave_the_compilation_to_numba():
    listener = two_cores.TwoCoreCompile()
    here = []
    listener.watch(_double, plan=lambda args: ([(_Job(lambda: 1 / 0), args)],
                                               [(_Job(lambda: here.append(1) or 1 / 0), args)]))
    listener.on_start(_event(_double))
    assert here == [1]
    assert listener.last.forked and not listener.last.child_ok
    assert _double(2.0) == 4.0


@pytest.mark.skipif(sys.platform != "linux", reason="the split forks: Linux only")
def test_an_interrupt_while_compiling_here_kills_the_child():
    listener = two_cores.TwoCoreCompile()
    started = []

    def interrupt():
        started.append(time.perf_counter())
        raise KeyboardInterrupt

    listener.watch(_double, plan=lambda args: ([(_Job(lambda: time.sleep(60)), args)], [(_Job(interrupt), args)]))
    before = set(_children())
    with pytest.raises(KeyboardInterrupt):
        listener.on_start(_event(_double))
    assert started and set(_children()) == before  # the sleeping child is gone, and reaped
    assert time.perf_counter() - started[0] < 30


@pytest.mark.skipif(sys.platform != "linux", reason="the split forks: Linux only")
def test_an_interrupt_right_after_the_fork_kills_the_child(monkeypatch):
    """SIGTERM (a KeyboardInterrupt in the CLI) landing between the fork and the wait, in a process
    with another thread (as a sweep worker's watchdog; the signal may reach that thread): the child
    is still killed and reaped, not left compiling on its own."""
    listener = two_cores.TwoCoreCompile()
    listener.watch(_double, plan=lambda args: ([(_Job(lambda: time.sleep(60)), args)], ()))
    real_fork = os.fork

    def fork_then_signal():
        pid = real_fork()
        if pid:  # the signal reaches the other thread; Python runs its handler here, unless the split holds it
            signal.pthread_kill(other.ident, signal.SIGTERM)
            time.sleep(0.2)
        return pid

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    stop = threading.Event()
    def wait():
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})  # (whatever a test before left blocked)
        stop.wait()

    other = threading.Thread(target=wait, daemon=True)
    other.start()
    before = set(_children())
    saved = signal.signal(signal.SIGTERM, interrupt)
    left, raised = set(), False
    try:
        monkeypatch.setattr(os, "fork", fork_then_signal)
        try:
            listener.on_start(_event(_double))
        except KeyboardInterrupt:
            raised = True
        monkeypatch.undo()
        left = set(_children()) - before
        handler = signal.getsignal(signal.SIGTERM)
    finally:
        signal.signal(signal.SIGTERM, saved)
        stop.set()
        for pid in left:  # (only when the test fails: no sleeper left behind)
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
    assert raised and left == set()
    assert handler is interrupt  # the handler as it was


# A process whose split's child sleeps (its pid in a file) while this process is killed by SIGKILL.
KILLED = """
import os, signal, sys, time
from poledrone.sim import two_cores

class Job:
    overloads = {}
    def __init__(self, action):
        self.action = action
    def compile(self, sig):
        self.action()

def sleep():
    with open(sys.argv[1] + ".tmp", "w") as f:
        f.write(str(os.getpid()))
    os.replace(sys.argv[1] + ".tmp", sys.argv[1])
    time.sleep(60)

def die():
    while not os.path.exists(sys.argv[1]):
        time.sleep(0.01)
    time.sleep(0.2)  # the child is past its setup
    os.kill(os.getpid(), signal.SIGKILL)

listener = two_cores.TwoCoreCompile()
dispatcher = object()
listener.watch(dispatcher, plan=lambda args: ([(Job(sleep), ())], [(Job(die), ())]))
listener.on_start(type("Event", (), {"data": {"dispatcher": dispatcher, "args": ()}})())
"""


@pytest.mark.skipif(sys.platform != "linux", reason="the split forks: Linux only")
def test_the_child_dies_with_a_killed_process(tmp_path):
    pid_file = tmp_path / "child.pid"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", KILLED, str(pid_file)], env=env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    child = int(pid_file.read_text())
    deadline = time.monotonic() + 10
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    alive = _alive(child)
    if alive:  # (only when the test fails)
        os.kill(child, signal.SIGKILL)
    assert not alive


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie has ended)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except OSError:
        return False


def _children() -> list[int]:
    """This process's live (or zombie) children."""
    me = os.getpid()
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == me:
                found.append(int(entry))
    return found
