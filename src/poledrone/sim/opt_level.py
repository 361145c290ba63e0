"""The LLVM optimization level poledrone's kernels compile at: -O2 unless numba's level was chosen.

numba optimizes every function at ``NUMBA_OPT`` (default 3).  For these kernels -O3 costs about
a third more compilation than -O2 and buys nothing: on the 2-core benchmark machine the first
compile took 9.3-11.1 s at -O3 and 7.5-7.8 s at -O2, the integration ran at the same speed
(8.7-9.2 ms per 15-s run at batch 16 either way), and the states were bit for bit the same (no
level changes floating-point results without fast-math).  So while numba compiles one of
poledrone's functions (and whatever that compilation compiles in turn), :class:`KernelOptLevel`
sets ``numba.config.OPT`` to :data:`KERNEL_OPT` and puts the previous value back when that
outermost compilation ends; other numba code in the process keeps its level.

A level chosen for numba wins: ``NUMBA_OPT`` in the environment (read at each compilation,
like numba does), a ``.numba_config.yaml``, or ``numba.config.OPT`` set to anything but numba's
default 3.  The level applies to what is compiled: numba's cache does not record it, so kernels
already in the cache are loaded as they were built.

numba compiles under its global compiler lock and ends its compile events even when the
compilation raises, so the level is restored on every path.  numba re-reads its environment at
the start of each compilation (``reload_config``); the listener does that first, so the
compiler's own re-read finds nothing new and keeps the level set here.  The level takes effect
because this numba builds its optimization pipelines when it optimizes a module (checked by
``tests/test_startup.py``).
"""

from __future__ import annotations

import os

from numba.core import config, event

KERNEL_OPT = "2"
NUMBA_DEFAULT_OPT = 3
PREFIX = "poledrone."  # the modules whose compilations the level applies to


def _ours(ev) -> bool:
    dispatcher = (ev.data or {}).get("dispatcher")
    module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
    return module.startswith(PREFIX)


def _chosen(environ) -> bool:
    """Someone chose numba's level: the environment, numba's config file (what numba last read,
    file and environment together, is its reloader's ``old_environ``), or a change at run time."""
    read = getattr(getattr(config, "_env_reloader", None), "old_environ", None) or {}
    return (bool(environ.get("NUMBA_OPT")) or read.get("NUMBA_OPT") is not None
            or int(config.OPT) != NUMBA_DEFAULT_OPT or config.OPT.is_opt_max)


class KernelOptLevel(event.Listener):
    """A ``numba:compile`` listener: :data:`KERNEL_OPT` for the duration of an outermost
    compilation of one of poledrone's functions (nested compilations inherit it)."""

    def __init__(self, *, level: str = KERNEL_OPT, environ=os.environ):
        self.level = config._process_opt_level(level)
        self.environ = environ
        self.depth = 0
        self.saved = None

    def on_start(self, ev) -> None:
        if self.depth == 0:
            if not _ours(ev):
                return
            config.reload_config()  # absorb any change of the environment now, not in the compiler
            if not _chosen(self.environ):
                self.saved = config.OPT
                config.OPT = self.level
        self.depth += 1

    def on_end(self, ev) -> None:
        if self.depth == 0:
            return
        self.depth -= 1
        if self.depth == 0:
            if self.saved is not None and config.OPT is self.level:  # nobody changed it meanwhile
                config.OPT = self.saved
            self.saved = None


_installed: KernelOptLevel | None = None


def install(*, environ=os.environ) -> KernelOptLevel | None:
    """Register the process's one :class:`KernelOptLevel` (again: the same one) unless ``NUMBA_OPT``
    is set in ``environ``; returns it."""
    global _installed
    if environ.get("NUMBA_OPT"):
        return None
    if _installed is None:
        _installed = KernelOptLevel(environ=environ)
        event.register("numba:compile", _installed)
    return _installed
