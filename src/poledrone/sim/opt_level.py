"""The LLVM optimization level poledrone's kernels compile at: -O2 unless ``NUMBA_OPT`` is set.

numba optimizes every function at ``NUMBA_OPT`` (default 3).  For these kernels -O3 costs about
a third more compilation than -O2 and buys nothing: on the 2-core benchmark machine the first
compile took 9.3-11.1 s at -O3 and 7.5-7.8 s at -O2, the integration ran at the same speed
(8.7-9.2 ms per 15-s run at batch 16 either way), and the states were bit for bit the same (no
level changes floating-point results without fast-math).  So while numba compiles one of
poledrone's functions (and whatever that compilation compiles in turn), :class:`KernelOptLevel`
sets ``numba.config.OPT`` to :data:`KERNEL_OPT` and puts the previous value back when that
outermost compilation ends; other numba code in the process keeps its level.  A user who sets
``NUMBA_OPT`` keeps that level for the kernels too.

numba compiles under its global compiler lock, and its compile events end even when the
compilation raises, so the level is restored on every path.
"""

from __future__ import annotations

import os

from numba.core import config, event

KERNEL_OPT = "2"
PREFIX = "poledrone."  # the modules whose compilations the level applies to


def _ours(ev) -> bool:
    dispatcher = (ev.data or {}).get("dispatcher")
    module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
    return module.startswith(PREFIX)


class KernelOptLevel(event.Listener):
    """A ``numba:compile`` listener: :data:`KERNEL_OPT` for the duration of an outermost
    compilation of one of poledrone's functions (nested compilations inherit it)."""

    def __init__(self, *, level: str = KERNEL_OPT):
        self.level = config._process_opt_level(level)
        self.depth = 0
        self.saved = None

    def on_start(self, ev) -> None:
        if self.depth == 0:
            if not _ours(ev):
                return
            self.saved = config.OPT
            config.OPT = self.level
        self.depth += 1

    def on_end(self, ev) -> None:
        if self.depth == 0:
            return
        self.depth -= 1
        if self.depth == 0:
            config.OPT, self.saved = self.saved, None


def install(*, environ=os.environ) -> KernelOptLevel | None:
    """Register a :class:`KernelOptLevel` unless ``NUMBA_OPT`` is set in ``environ``; returns it."""
    if environ.get("NUMBA_OPT"):
        return None
    listener = KernelOptLevel()
    event.register("numba:compile", listener)
    return listener
