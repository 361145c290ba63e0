"""A cold integrator compiles on two cores: part of it in a forked process, the rest here.

numba compiles a function's callees one after the other, in the process that needs them.  The
integrator's first compilation (:func:`~poledrone.sim.kernel.integrate`, 8-9 s on the 2-core
benchmark machine) is mostly its callees: the loop's evaluation alone is about half of it.  When
numba starts compiling a watched function (it announces a compilation only after its disk cache
had no copy), :class:`TwoCoreCompile` asks the function's *plan* which callees it will compile
and with which argument types, then forks: the child compiles the plan's ``ahead`` callees into
numba's cache and exits; this process compiles the ``here`` callees meanwhile, waits for the
child, and lets numba go on, which now finds every callee compiled or cached.  The compiled code
is the same either way (numba's cache holds what the child compiled), so the results are too.

Where the plan's types miss what the function really calls, numba compiles the callee again
here: slower, not wrong, except for a callee both processes reach (the plant, which the child's
evaluation calls): the two would then save different signatures into its cache index at the same
moment, which numba does not lock (``tests/test_two_cores.py`` checks the plan's plant is the one
the evaluation calls).  A child that fails or is killed costs only its work: numba then
compiles that callee here.  The child says nothing (its stdout and stderr are /dev/null), takes
the default action on SIGINT and SIGTERM, and is killed if this process is interrupted while it
waits (both signals are held from just before the fork until the child's pid is kept, then raised
again) or dies; it never returns into the caller's code (``os._exit``).

Only on Linux (``os.fork`` elsewhere is either missing or unsafe with system frameworks), and
only once per watched signature in a process.  The listener must be registered before
:mod:`poledrone.sim.opt_level`'s, so that a compilation here is an outermost one for it and an
interrupt raised here leaves no listener half way through a compilation.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any
from contextlib import contextmanager
from dataclasses import dataclass

from numba.core import event

Job = tuple[Any, tuple]  # (numba dispatcher, tuple of numba argument types)
Plan = Callable[[tuple], tuple[Sequence[Job], Sequence[Job]]]  # argument types -> (ahead, here)
INTERRUPTS = (signal.SIGINT, signal.SIGTERM)
PR_SET_PDEATHSIG = 1  # linux/prctl.h


@dataclass(frozen=True)
class Split:
    """What one split compilation did (:attr:`TwoCoreCompile.last`).

    Attributes
    ----------
    function : the watched function's name
    forked : whether a child compiled the ``ahead`` jobs (False: none to do, or no fork here)
    child_ok : the child exited with status 0
    here_s : seconds this process spent on the ``here`` jobs
    waited_s : seconds it then waited for the child
    """

    function: str
    forked: bool
    child_ok: bool
    here_s: float
    waited_s: float


class TwoCoreCompile(event.Listener):
    """A ``numba:compile`` listener splitting the first compilation of watched functions over two
    processes (:meth:`watch` registers a function and its plan)."""

    def __init__(self):
        self.plans: dict[int, Plan] = {}
        self.done: set[tuple[int, tuple]] = set()
        self.last: Split | None = None

    def watch(self, dispatcher, *, plan: Plan) -> None:
        """Split ``dispatcher``'s compilations with ``plan`` (argument types -> (ahead, here))."""
        self.plans[id(dispatcher)] = plan

    def on_start(self, ev) -> None:
        data = ev.data or {}
        dispatcher = data.get("dispatcher")
        plan = self.plans.get(id(dispatcher))
        if plan is None:
            return
        args = tuple(data.get("args") or ())
        key = (id(dispatcher), args)
        if key in self.done:
            return
        self.done.add(key)
        try:
            ahead, here = plan(args)
        except Exception:  # a plan that cannot read these types: numba compiles as it would
            return
        ahead = [(d, sig) for d, sig in ahead if tuple(sig) not in d.overloads]
        fork = bool(ahead) and sys.platform == "linux"
        pid = 0
        t0 = t1 = time.perf_counter()
        forked = child_ok = False
        try:
            if fork:
                # an interrupt between the fork and the assignment would leave the child neither
                # awaited nor killed (and, in the child, unwind its copy of this stack into the caller)
                with _interrupts_held() as came:
                    pid = _fork_compiler(ahead, came=came)
            forked = bool(pid)
            for d, sig in here:
                try:
                    d.compile(tuple(sig))
                except Exception:  # the function's own compilation reports it, with its context
                    pass
            t1 = time.perf_counter()
            if pid:
                child_ok = _wait(pid)
                pid = 0
        finally:
            if pid:  # interrupted: the child's work is not awaited
                _kill(pid)
        self.last = Split(function=getattr(dispatcher, "__name__", "?"), forked=forked, child_ok=child_ok,
                          here_s=t1 - t0, waited_s=time.perf_counter() - t1)

    def on_end(self, ev) -> None:
        pass


def _fork_compiler(jobs: Sequence[Job], *, came: list[int]) -> int:
    """Fork a child compiling ``jobs`` into numba's cache; its pid (0 if the fork failed).

    Called with SIGINT and SIGTERM held (:func:`_interrupts_held`, ``came`` the ones that came):
    the child gives them their default action, ends if one came before, and is killed when this
    process dies, however it dies (Linux ``PR_SET_PDEATHSIG``: no orphan compiling on, holding
    this process's files).
    """
    parent = os.getpid()
    try:
        pid = os.fork()
    except OSError:
        return 0
    if pid:
        return pid
    code = 1
    try:
        for s in INTERRUPTS:
            signal.signal(s, signal.SIG_DFL)
        _die_with(parent)
        if not came:
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 1)
            os.dup2(null, 2)
            for d, sig in jobs:
                d.compile(tuple(sig))
            code = 0
    finally:
        os._exit(code)


def _die_with(parent: int) -> None:
    """In the child: SIGKILL when process ``parent`` dies (or at once if it is gone already)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):  # no prctl: the child ends with its compilation
        pass
    if os.getppid() != parent:
        os._exit(1)


def _wait(pid: int) -> bool:
    """Reap the child; whether it exited with status 0."""
    while True:
        try:
            _, status = os.waitpid(pid, 0)
        except ChildProcessError:
            return False
        except InterruptedError:
            continue
        return os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0


def _kill(pid: int) -> None:
    """Kill and reap the child, a second interrupt held until it is reaped (no zombie)."""
    with _interrupts_held():
        try:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        except OSError:
            pass


@contextmanager
def _interrupts_held() -> Iterator[list[int]]:
    """Inside, SIGINT and SIGTERM are only recorded (the list given); on leaving, their handlers
    are back and each one that came is raised again.

    Python runs a signal's handler in the main thread, whichever thread the signal reached (so
    blocking it in this thread would not do); in any other thread this does nothing: no handler
    can interrupt it.
    """
    came: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield came
        return
    saved = {s: signal.signal(s, lambda signum, frame: came.append(signum)) for s in INTERRUPTS}
    try:
        yield came
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
        for s in dict.fromkeys(came):
            signal.raise_signal(s)


_installed: TwoCoreCompile | None = None


def install() -> TwoCoreCompile:
    """Register the process's one :class:`TwoCoreCompile` (again: the same one); returns it."""
    global _installed
    if _installed is None:
        _installed = TwoCoreCompile()
        event.register("numba:compile", _installed)
    return _installed
