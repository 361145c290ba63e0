"""Start-up: numba's cache folder, the compile notice, and what each command imports."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import tempfile
import types
from pathlib import Path

import numba
import pytest
from numba.core import event
from typer.testing import CliRunner

from conftest import CONFIGS, ROOT
from poledrone.cli import app
from poledrone.sim import numba_cache, opt_level
from poledrone.sim.numba_cache import COMPILE_MESSAGE, cache_dir, compile_announcer, use_writable_cache


# --------------------------------------------------------------------------- the cache folder
def test_writable_package_keeps_numbas_default(tmp_path):
    kernels = [tmp_path / "sim", tmp_path / "model"]
    kernels[0].mkdir()
    kernels[1].mkdir()
    (kernels[0] / "__pycache__").mkdir()  # one exists, the other can be created
    assert cache_dir(kernel_dirs=kernels, environ={"HOME": str(tmp_path)}) is None


def test_users_numba_cache_dir_stands(tmp_path):
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    env = {"NUMBA_CACHE_DIR": "/somewhere/else", "HOME": str(tmp_path)}
    assert cache_dir(kernel_dirs=[blocked / "sim"], environ=env) is None


def test_unwritable_package_goes_to_the_user_cache(tmp_path):
    blocked = tmp_path / "a_file"  # a __pycache__ under a file can never be created
    blocked.write_text("")
    home = tmp_path / "home"
    fp = numba_cache.fingerprint([blocked / "sim"])
    got = cache_dir(kernel_dirs=[blocked / "sim"], environ={"HOME": str(home)})
    assert got == str(home / ".cache" / "poledrone" / "numba" / fp)
    xdg = tmp_path / "xdg"
    got = cache_dir(kernel_dirs=[blocked / "sim"], environ={"HOME": str(home), "XDG_CACHE_HOME": str(xdg)})
    assert got == str(xdg / "poledrone" / "numba" / fp)
    assert cache_dir(kernel_dirs=[blocked / "sim"], environ={"NUMBA_CACHE_DIR": "", "XDG_CACHE_HOME": str(xdg)}) \
        == str(xdg / "poledrone" / "numba" / fp)  # an empty NUMBA_CACHE_DIR is unset for numba too


def test_unwritable_package_and_user_cache_go_to_a_private_temporary_folder(tmp_path, monkeypatch):
    # a read-only image run with HOME=/nonexistent under a read-only root: numba found no folder
    # to cache in and every run failed ("cannot cache function ...: no locator available")
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    fp = numba_cache.fingerprint([blocked / "sim"])
    for env in ({"HOME": str(blocked / "home")}, {"XDG_CACHE_HOME": str(blocked / "xdg")}):
        got = cache_dir(kernel_dirs=[blocked / "sim"], environ=env)
        assert got == str(tmp_path / "tmp" / f"poledrone-{os.getuid()}" / "numba" / fp)
        assert numba_cache._writable(Path(got))
    assert (tmp_path / "tmp" / f"poledrone-{os.getuid()}").stat().st_mode & 0o777 == 0o700
    # a folder of that name this user does not own alone is not used (cache files are pickles)
    os.chmod(tmp_path / "tmp" / f"poledrone-{os.getuid()}", 0o777)
    got = cache_dir(kernel_dirs=[blocked / "sim"], environ={"HOME": str(blocked / "home")})
    assert Path(got).parent == tmp_path / "tmp" and Path(got).name.startswith("poledrone-numba-")
    assert numba_cache._writable(Path(got))


def test_read_only_pycache_goes_to_the_user_cache(tmp_path, monkeypatch):
    site = tmp_path / "site-packages" / "poledrone"
    for d in ("sim", "model"):
        (site / d / "__pycache__").mkdir(parents=True)
    read_only = str(site / "model" / "__pycache__")
    real_access = os.access
    # the suite may run as root, for whom permission bits do not deny: a read-only mount
    monkeypatch.setattr(numba_cache.os, "access", lambda p, mode: False if str(p) == read_only else real_access(p, mode))
    got = cache_dir(kernel_dirs=[site / "sim", site / "model"], environ={"XDG_CACHE_HOME": str(tmp_path / "c")})
    assert got == str(tmp_path / "c" / "poledrone" / "numba" / numba_cache.fingerprint([site / "sim", site / "model"]))


def test_use_writable_cache_sets_the_environment_and_numbas_config(tmp_path, monkeypatch):
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    monkeypatch.setattr(numba_cache, "KERNEL_DIRS", (blocked / "sim",))
    # set, then deleted: monkeypatch records the variable's state before the test, so its undo
    # also removes what use_writable_cache sets (a bare delenv of an absent variable records
    # nothing, and the test's cache folder leaked into every later subprocess)
    monkeypatch.setenv("NUMBA_CACHE_DIR", "")
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setattr(numba.config, "CACHE_DIR", numba.config.CACHE_DIR)  # restored afterwards
    want = str(tmp_path / "xdg" / "poledrone" / "numba" / numba_cache.fingerprint([blocked / "sim"]))
    assert use_writable_cache() == want
    assert os.environ["NUMBA_CACHE_DIR"] == want
    assert numba.config.CACHE_DIR == want
    assert use_writable_cache() is None  # now set: left alone
    monkeypatch.undo()
    assert "NUMBA_CACHE_DIR" not in os.environ or os.environ["NUMBA_CACHE_DIR"] != want


def test_the_installed_package_uses_its_own_pycache_here():
    # this checkout is writable, so numba's default (beside the source) is kept
    assert cache_dir(kernel_dirs=numba_cache.KERNEL_DIRS, environ={}) is None


# --------------------------------------------------------------------------- the compile notice
def _function_of_module(module: str):
    """A fresh function whose ``__module__`` is ``module`` (numba reads it from its globals)."""
    src = compile("def f(x):\n    return 2.0 * x + 1.0\n", "<test>", "exec")
    namespace = {"__name__": module}
    exec(src, namespace)
    return types.FunctionType(namespace["f"].__code__, namespace, "f")


def test_compile_notice_once_and_only_for_poledrone_kernels():
    out = io.StringIO()
    with event.install_listener("numba:compile", compile_announcer(out)):
        assert numba.njit(_function_of_module("someone.else"))(1.0) == 3.0
        assert out.getvalue() == ""
        assert numba.njit(_function_of_module("poledrone.sim.fake"))(1.0) == 3.0
        assert out.getvalue() == COMPILE_MESSAGE + "\n"
        assert numba.njit(_function_of_module("poledrone.sim.other"))(2.0) == 5.0
        assert out.getvalue() == COMPILE_MESSAGE + "\n"  # once


def test_loaded_kernels_say_nothing():
    fn = numba.njit(_function_of_module("poledrone.sim.fake2"))
    fn(1.0)  # compiled before the listener: calling it again compiles nothing
    out = io.StringIO()
    with event.install_listener("numba:compile", compile_announcer(out)):
        assert fn(4.0) == 9.0
    assert out.getvalue() == ""


def test_run_reproduce_and_sweep_turn_the_notice_on(monkeypatch, tmp_path):
    calls = []
    monkeypatch.setattr(numba_cache, "announce_compilation", lambda: calls.append(1))
    r = CliRunner().invoke(app, ["run", str(CONFIGS / "setpoint.yaml"), "--out", str(tmp_path / "r.h5"),
                                 "--set", "simulation.duration=0.1"])
    assert r.exit_code == 0, r.output
    assert calls == [1]


# --------------------------------------------------------------------------- the kernels' LLVM level
class _OptRecorder(event.Listener):
    """Records numba.config.OPT at the start of every compilation (after the listeners before it)."""

    def __init__(self):
        self.seen = []

    def on_start(self, ev):
        self.seen.append((ev.data["dispatcher"].py_func.__module__, int(numba.config.OPT)))

    def on_end(self, ev):
        pass


def _installed_level():
    """The listener poledrone.sim.jit registered on import (None only when NUMBA_OPT is set)."""
    from poledrone.sim import jit

    if "NUMBA_OPT" in os.environ:
        assert jit.OPT_LEVEL is None
        pytest.skip("NUMBA_OPT is set: the kernels keep the user's level")
    assert jit.OPT_LEVEL is not None and opt_level.install() is jit.OPT_LEVEL  # one per process
    return jit.OPT_LEVEL


@pytest.fixture
def numba_level(monkeypatch):
    """Whatever a test does to the environment or numba's level, numba has its own level after it."""
    before = numba.config.OPT
    try:
        yield monkeypatch
    finally:
        monkeypatch.undo()
        numba.core.config.reload_config()
        numba.config.OPT = before


def test_kernels_compile_at_o2_and_other_code_keeps_its_level():
    level, before, recorder = _installed_level(), numba.config.OPT, _OptRecorder()
    assert int(level.level) == 2 and int(before) == 3  # numba's default, outside our compilations
    with event.install_listener("numba:compile", recorder):
        assert numba.njit(_function_of_module("someone.else"))(1.0) == 3.0
        assert numba.config.OPT == before
        inner = numba.njit(_function_of_module("someone.nested"))

        def outer(x):
            return inner(x) + 1.0

        outer.__module__ = "poledrone.sim.fake_outer"
        assert numba.njit(outer)(1.0) == 4.0  # compiles inner (not ours) inside ours: it inherits -O2
        assert numba.config.OPT == before and level.depth == 0
    assert recorder.seen == [("someone.else", 3), ("poledrone.sim.fake_outer", 2), ("someone.nested", 2)]


def _pipeline_levels(monkeypatch):
    """The optimization levels LLVM's pass pipelines are built at, as numba builds them."""
    from numba.core import codegen

    seen, real = [], codegen.CPUCodegen._pass_builder

    def spy(self, **kwargs):
        seen.append(int(kwargs.get("opt", numba.config.OPT)))
        return real(self, **kwargs)

    monkeypatch.setattr(codegen.CPUCodegen, "_pass_builder", spy)
    return seen


def test_llvm_builds_the_kernels_pipelines_at_o2(numba_level):
    _installed_level()
    seen = _pipeline_levels(numba_level)
    numba.njit(_function_of_module("poledrone.sim.fake_llvm"))(1.0)
    assert 2 in seen and 3 not in seen  # (0: numba's cheap inlining pass, at its own level)
    seen.clear()
    numba.njit(_function_of_module("someone.else_llvm"))(1.0)
    assert 3 in seen and 2 not in seen


def test_a_changed_environment_does_not_undo_the_level(numba_level):
    """numba re-reads its environment when it changed (the compiler does it at each compilation):
    another NUMBA_ variable set at run time leaves -O2 on; NUMBA_OPT set at run time wins."""
    _installed_level()
    seen = _pipeline_levels(numba_level)
    numba_level.setenv("NUMBA_DEBUG_CACHE", "0")
    numba.njit(_function_of_module("poledrone.sim.fake_env"))(1.0)
    assert 2 in seen and 3 not in seen
    seen.clear()
    numba_level.setenv("NUMBA_OPT", "1")
    numba.njit(_function_of_module("poledrone.sim.fake_env2"))(1.0)
    assert 1 in seen and 2 not in seen and int(numba.config.OPT) == 1  # the user's level, kept after
    assert numba.core.config._env_reloader.old_environ.get("NUMBA_OPT") == "1"  # what _chosen reads
    numba_level.delenv("NUMBA_OPT")
    numba_level.delenv("NUMBA_DEBUG_CACHE")
    numba.core.config.reload_config()
    assert int(numba.config.OPT) == 3 and "NUMBA_OPT" not in numba.core.config._env_reloader.old_environ


def test_a_level_changed_during_the_compilation_is_kept(numba_level):
    """A nested compilation that changes numba's level (someone's listener, or code run while
    compiling): after the outermost one, numba keeps that level, as it would without us."""
    _installed_level()
    one = numba.core.config._process_opt_level("1")

    class Changer(event.Listener):
        def on_start(self, ev):
            if ev.data["dispatcher"].py_func.__module__ == "someone.changer":
                numba.config.OPT = one

        def on_end(self, ev):
            pass

    inner = numba.njit(_function_of_module("someone.changer"))

    def outer(x):
        return inner(x) + 1.0

    outer.__module__ = "poledrone.sim.fake_changed"
    with event.install_listener("numba:compile", Changer()):
        assert numba.njit(outer)(1.0) == 4.0
    assert numba.config.OPT is one


def test_numbas_max_level_is_left_alone(numba_level):
    _installed_level()
    seen = _pipeline_levels(numba_level)
    numba_level.setattr(numba.config, "OPT", numba.core.config._process_opt_level("max"))
    numba.njit(_function_of_module("poledrone.sim.fake_max"))(1.0)
    assert 3 in seen and 2 not in seen and numba.config.OPT.is_opt_max


CONFIG_FILE_PROBE = """
import types, numba
from numba.core import codegen
import poledrone.sim.jit  # installs the listener
seen, real = [], codegen.CPUCodegen._pass_builder
def spy(self, **kw):
    seen.append(int(kw.get("opt", numba.config.OPT)))
    return real(self, **kw)
codegen.CPUCodegen._pass_builder = spy
ns = {"__name__": "poledrone.sim.fake_file"}
exec("def f(x):\\n    return x + 1.0\\n", ns)
numba.njit(types.FunctionType(ns["f"].__code__, ns, "f"))(1.0)
print(sorted(set(seen)))
"""


def test_a_level_in_numbas_config_file_is_left_alone(tmp_path):
    (tmp_path / ".numba_config.yaml").write_text("opt: '3'\n")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_OPT"}
    out = subprocess.run([sys.executable, "-c", CONFIG_FILE_PROBE], cwd=tmp_path, env=env, capture_output=True,
                         text=True, check=True).stdout
    assert json.loads(out) == [0, 3]  # numba's cheap pass, then the file's level: not -O2


def test_the_kernels_level_is_restored_when_a_compilation_fails():
    level, before = _installed_level(), numba.config.OPT

    def bad(x):
        return undefined_name(x)  # noqa: F821  (a typing error, raised from inside the compilation)

    bad.__module__ = "poledrone.sim.fake_bad"
    with pytest.raises(numba.core.errors.TypingError):
        numba.njit(bad)(1.0)
    assert numba.config.OPT == before and level.depth == 0


def test_a_users_numba_opt_is_left_alone(numba_level):
    assert opt_level.install(environ={"NUMBA_OPT": "3"}) is None
    installed = _installed_level()
    seen = _pipeline_levels(numba_level)
    event.unregister("numba:compile", installed)  # only listeners that see the user's choice
    try:
        for environ, want in (({"NUMBA_OPT": "3"}, 3), ({}, 2)):
            seen.clear()
            with event.install_listener("numba:compile", opt_level.KernelOptLevel(environ=environ)):
                numba.njit(_function_of_module(f"poledrone.sim.fake_user{want}"))(1.0)
            assert want in seen and ({2, 3} - {want}).isdisjoint(seen), (environ, seen)
        seen.clear()
        numba_level.setattr(numba.config, "OPT", numba.core.config._process_opt_level("1"))  # set at run time
        with event.install_listener("numba:compile", opt_level.KernelOptLevel(environ={})):
            numba.njit(_function_of_module("poledrone.sim.fake_user1"))(1.0)
        assert 1 in seen and 2 not in seen
    finally:
        event.register("numba:compile", installed)


# --------------------------------------------------------------------------- what a command imports
PROBE = """
import json, sys
from typer.testing import CliRunner
from poledrone.cli import app
r = CliRunner().invoke(app, sys.argv[1:])
assert r.exit_code == 0, r.output
print(json.dumps(sorted(sys.modules)))
"""
HEAVY = ("numpy", "scipy", "numba", "h5py", "control", "matplotlib", "rich", "dask", "xarray")


def _imported(*args) -> set[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", PROBE, *map(str, args)], capture_output=True, text=True,
                         env=env, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    return set(json.loads(out.stdout.splitlines()[-1]))


def _tops(modules: set[str]) -> set[str]:
    return {m for m in modules if m in HEAVY} | {m for m in modules if m.startswith(("scipy.signal", "scipy.optimize"))}


def test_validate_imports_no_numerics():
    assert _tops(_imported("validate", CONFIGS / "circle.yaml")) == set()


def test_design_imports_neither_numba_nor_python_control():
    assert _tops(_imported("design", CONFIGS / "observer_fast.yaml")) == {"numpy", "scipy"}


def test_run_imports_neither_python_control_nor_plotting(tmp_path):
    got = _tops(_imported("run", CONFIGS / "observer_fast.yaml", "--out", tmp_path / "r.h5",
                          "--set", "simulation.duration=2.5"))
    assert got == {"numpy", "scipy", "numba", "h5py"}
    assert Path(tmp_path / "r.h5").is_file()


@pytest.mark.parametrize("save", ["none", "failed"])
def test_a_sweep_that_writes_no_trace_file_imports_no_h5py(tmp_path, save):
    """The points complete, so neither setting writes a file: h5py's import (37 ms, once per worker)
    is not paid."""
    got = _tops(_imported("sweep", CONFIGS / "circle.yaml", "--set", "simulation.duration=0.3",
                          "--grid", "plant.mass=0.5,0.52", "--workers", "1", "--save-traces", save,
                          "--out", tmp_path / "sweep"))
    assert "h5py" not in got and "numba" in got
    assert not list((tmp_path / "sweep").rglob("*.h5"))


def test_a_changed_kernel_source_empties_the_stale_cache(tmp_path):
    # numba unpickles an index before checking it is fresh: a vanished type would crash the load
    sim = tmp_path / "sim"
    (sim / "__pycache__").mkdir(parents=True)
    (sim / "kernel.py").write_text("x = 1\n")
    stale = sim / "__pycache__" / "kernel.step-10.py311.nbi"
    stale.write_bytes(b"old index")
    assert numba_cache.purge_stale([sim]) == [stale] and not stale.exists()
    fresh = sim / "__pycache__" / "kernel.step-10.py311.nbi"
    fresh.write_bytes(b"new index")
    assert numba_cache.purge_stale([sim]) == [] and fresh.exists()  # same source: kept
    (sim / "kernel.py").write_text("x = 2\n")
    assert numba_cache.purge_stale([sim]) == [fresh]  # the source changed: emptied again
    assert numba_cache.fingerprint([sim]) != numba_cache.fingerprint([tmp_path / "nothing"])


# --------------------------------------------------------------------------- the console process
MAIN_PROBE = """
import atexit, json, sys
from poledrone.cli import main
def report():
    lazy = [m for m in ("numpy.f2py", "numpy.testing") if type(sys.modules.get(m)).__name__ == "_LazyModule"]
    print(json.dumps({"modules": sorted(sys.modules), "lazy": lazy}), file=sys.__stderr__)
atexit.register(report)
sys.argv = ["poledrone", *sys.argv[1:]]
main()
"""


def test_the_console_run_imports_what_it_uses_and_no_more(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", MAIN_PROBE, "run", str(CONFIGS / "setpoint.yaml"), "--out",
                          str(tmp_path / "r.h5"), "--set", "simulation.duration=0.5"],
                         capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stderr.splitlines()[-1])
    assert _tops(set(got["modules"])) == {"numpy", "scipy", "numba", "h5py"}
    # scipy touches numpy.f2py and numpy.testing; the command never runs their code
    assert got["lazy"] == ["numpy.f2py", "numpy.testing"]
    assert "numpy.f2py.f2py2e" not in got["modules"] and "numpy.testing._private.utils" not in got["modules"]


def test_lazy_modules_still_work_when_used():
    code = ("from poledrone.shell import process_start; process_start(environ={}); import numpy, scipy.linalg; "
            "import numpy.testing as t; t.assert_allclose(1.0, 1.0); ok = callable(numpy.f2py.get_include); "
            "print(type(numpy.f2py).__name__, ok)")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["module", "True"]  # loaded on first use


def test_openblas_threads_default_to_one_unless_set():
    from poledrone.shell import process_start

    env: dict[str, str] = {}
    process_start(environ=env)
    assert env["OPENBLAS_NUM_THREADS"] == "1"
    env = {"OPENBLAS_NUM_THREADS": "4"}
    process_start(environ=env)
    assert env["OPENBLAS_NUM_THREADS"] == "4"


def test_long_commands_turn_the_garbage_collector_back_on(tmp_path):
    import gc

    was = gc.isenabled()
    try:
        for args, on in ((["validate", str(CONFIGS / "circle.yaml")], False),
                         (["plot", str(tmp_path / "none.h5")], True),  # a bad path: exit 2, after the callback
                         (["sweep", str(tmp_path / "none.yaml")], True),
                         (["compare", str(tmp_path / "a.csv"), str(tmp_path / "b.csv")], False)):
            gc.disable()  # as main() leaves it
            CliRunner().invoke(app, args)
            assert gc.isenabled() is on, args
    finally:
        (gc.enable if was else gc.disable)()
