"""Signals of a sweep: SIGTERM is a Ctrl-C, a shutdown is not cut short, workers die with the sweep.

In the sweep's process, :class:`Interrupts` turns SIGTERM into ``KeyboardInterrupt`` (so
``kill PID`` stops a sweep exactly like Ctrl-C: workers stopped, table kept, exit 130) and,
once the sweep is interrupted, ignores further SIGINT/SIGTERM until the workers are stopped.
In a pool worker, :func:`die_with_parent` makes sure a worker never outlives the sweep, even
one killed by SIGKILL: the kernel sends it SIGTERM when its parent dies (Linux
``PR_SET_PDEATHSIG``), and a watchdog thread ends it once its parent is gone (elsewhere).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

PR_SET_PDEATHSIG = 1  # linux/prctl.h
WATCH_PERIOD_S = 0.5  # how often a worker's watchdog looks for its parent
UNWIND_GRACE_S = 3.0  # after the parent died: time for the SIGTERM handler to unwind a batch


def _as_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


class Interrupts:
    """Context manager of a sweep's signal handlers (main thread only; a no-op elsewhere).

    Inside, SIGTERM raises ``KeyboardInterrupt`` like SIGINT; :meth:`shield` ignores both from
    then on (call it once interrupted, before the workers are stopped).  Leaving restores the
    handlers found on entry.
    """

    def __init__(self) -> None:
        self.saved: dict[int, object] = {}

    def __enter__(self) -> "Interrupts":
        if threading.current_thread() is threading.main_thread():
            self.saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
            signal.signal(signal.SIGTERM, _as_interrupt)
        return self

    def shield(self) -> None:
        """Ignore SIGINT and SIGTERM until the block ends: a second Ctrl-C must not cut the shutdown short."""
        for s in self.saved:
            signal.signal(s, signal.SIG_IGN)

    def __exit__(self, *exc) -> None:
        for s, handler in self.saved.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)


def _watch(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(WATCH_PERIOD_S)
    time.sleep(UNWIND_GRACE_S)  # PR_SET_PDEATHSIG's SIGTERM may be unwinding a batch
    os._exit(128 + signal.SIGTERM)


def die_with_parent(parent: int) -> None:
    """Make this (worker) process end when process ``parent`` ends, however it ends."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):  # no libc symbol: the watchdog alone
            pass
    if os.getppid() != parent:  # the parent died before the death signal was armed
        os._exit(128 + signal.SIGTERM)
    threading.Thread(target=_watch, args=(parent,), name="poledrone-watchdog", daemon=True).start()
