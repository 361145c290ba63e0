"""numba's on-disk cache of the simulation kernels: where it lives, and a note while it is filled.

numba caches a compiled kernel beside its source, in the package's ``__pycache__``
folders.  When the package is installed read-only (a system site-packages, a container
image), :func:`use_writable_cache` points ``NUMBA_CACHE_DIR`` at a user cache folder
instead, before numba is imported (``poledrone.sim`` calls it on import), so the kernels
are compiled once per user rather than in every process.

numba reads a cache index before it checks that the index is fresh, and unpickling an index
that names a type the new source no longer has fails (``Can't get attribute ...``) instead of
recompiling.  So the cache is tied to the kernels' source: a fingerprint of ``sim/`` and
``model/`` names the user cache folder, and :func:`purge_stale` empties a ``__pycache__``
whose stamp is another fingerprint.

A cold cache costs seconds of compilation; :func:`announce_compilation` makes the
command say so on stderr, once, when numba starts compiling one of poledrone's kernels
(numba reports a compilation only when its cache had no usable copy).
"""

from __future__ import annotations

import hashlib
import os
import stat
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent
# folders of the modules whose functions numba compiles with cache=True
KERNEL_DIRS = (PACKAGE / "sim", PACKAGE / "model")
COMPILE_MESSAGE = "compiling the simulation kernels (first run only, about 6 s)..."
STAMP = "poledrone-kernels.stamp"  # in a __pycache__: the fingerprint its numba files belong to


def fingerprint(kernel_dirs: Sequence[Path]) -> str:
    """A short hash of the kernels' source (every ``*.py`` in ``kernel_dirs``)."""
    h = hashlib.sha256()
    for folder in kernel_dirs:
        for path in sorted(Path(folder).glob("*.py")):
            h.update(path.name.encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def purge_stale(kernel_dirs: Sequence[Path]) -> list[Path]:
    """Remove numba's cache files from every writable ``<kernel_dir>/__pycache__`` whose stamp is
    not the current :func:`fingerprint`, then stamp it; returns the files removed."""
    fp = fingerprint(kernel_dirs)
    removed = []
    for folder in kernel_dirs:
        cache = Path(folder) / "__pycache__"
        stamp = cache / STAMP
        try:
            if stamp.read_text() == fp:
                continue
        except OSError:
            pass
        if not _writable(cache):
            continue
        try:
            for f in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
                f.unlink(missing_ok=True)
                removed.append(f)
            cache.mkdir(exist_ok=True)
            tmp = cache / f".{STAMP}.{os.getpid()}"
            tmp.write_text(fp)
            os.replace(tmp, stamp)
        except OSError:  # another process is at it, or the folder went away: numba recompiles
            pass
    return removed


def _writable(folder: Path) -> bool:
    """``folder`` is a writable directory, or can be created in one."""
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            return False
        probe = probe.parent
    return probe.is_dir() and os.access(probe, os.W_OK | os.X_OK)


def cache_dir(*, kernel_dirs: Sequence[Path], environ: Mapping[str, str]) -> str | None:
    """The folder numba should cache in, or None to leave numba's choice alone.

    Parameters
    ----------
    kernel_dirs : folders holding the cached kernels' source files
    environ : the environment (``os.environ``)

    Returns
    -------
    None when ``NUMBA_CACHE_DIR`` is already set (the user's choice stands) or when every
    ``<kernel_dir>/__pycache__`` is writable (numba's default, beside the source); else
    ``$XDG_CACHE_HOME/poledrone/numba/<fingerprint>``, by default ``~/.cache/poledrone/numba/<fingerprint>``;
    when that cannot be written either (``HOME=/nonexistent`` on a read-only root), a folder of this
    user's alone in the temporary folder (:func:`_private_temporary`): numba refuses to run a kernel
    it has no folder to cache in.
    """
    if environ.get("NUMBA_CACHE_DIR"):
        return None
    if all(_writable(Path(d) / "__pycache__") for d in kernel_dirs):
        return None
    base = environ.get("XDG_CACHE_HOME") or os.path.join(environ.get("HOME") or os.path.expanduser("~"), ".cache")
    fp = fingerprint(kernel_dirs)
    folder = os.path.join(base, "poledrone", "numba", fp)
    try:  # made now, as numba would: permission bits alone do not say (root, a read-only mount)
        os.makedirs(folder, exist_ok=True)
        if os.access(folder, os.W_OK | os.X_OK):
            return folder
    except OSError:
        pass
    return _private_temporary(fp)


def _private_temporary(fp: str) -> str | None:
    """``<tmp>/poledrone-<uid>/numba/<fp>`` if ``<tmp>/poledrone-<uid>`` is a folder only this user can
    write (numba's cache files are pickles), else a new folder of this process; None without a
    writable temporary folder."""
    try:
        tmp = tempfile.gettempdir()
    except OSError:  # FileNotFoundError: no usable temporary folder
        return None
    uid = os.getuid() if hasattr(os, "getuid") else None
    if uid is not None:
        root = os.path.join(tmp, f"poledrone-{uid}")
        try:
            os.mkdir(root, 0o700)
        except OSError:
            pass
        try:
            st = os.lstat(root)
            if stat.S_ISDIR(st.st_mode) and st.st_uid == uid and not st.st_mode & 0o022:
                return os.path.join(root, "numba", fp)
        except OSError:
            pass
    try:
        return tempfile.mkdtemp(prefix="poledrone-numba-")
    except OSError:
        return None


def use_writable_cache() -> str | None:
    """Set ``NUMBA_CACHE_DIR`` if the package's ``__pycache__`` is read-only (else empty it of stale
    kernels); returns the folder set."""
    folder = cache_dir(kernel_dirs=KERNEL_DIRS, environ=os.environ)
    if folder is None and not os.environ.get("NUMBA_CACHE_DIR"):
        purge_stale(KERNEL_DIRS)
    if folder is not None:
        os.environ["NUMBA_CACHE_DIR"] = folder
        numba = sys.modules.get("numba")
        if numba is not None:  # imported before us: its config has read the environment already
            numba.config.CACHE_DIR = folder
    return folder


def compile_announcer(stream=None):
    """A numba event listener printing :data:`COMPILE_MESSAGE` once, at the first compilation
    of one of poledrone's kernels (``stream`` default: stderr at that moment)."""
    from numba.core import event

    class CompileAnnouncer(event.Listener):
        said = False

        def on_start(self, ev) -> None:
            dispatcher = (ev.data or {}).get("dispatcher")
            module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
            if not self.said and module.startswith("poledrone."):
                self.said = True
                try:
                    print(COMPILE_MESSAGE, file=stream or sys.stderr, flush=True)
                except (OSError, ValueError):  # a closed or broken stderr: compile anyway
                    pass

        def on_end(self, ev) -> None:
            pass

    return CompileAnnouncer()


_announcer = None


def announce_compilation() -> None:
    """From now on, say on stderr when one of poledrone's kernels compiles (once per process).

    Loading the kernels from numba's cache prints nothing.  Calling it again does nothing.
    """
    global _announcer
    if _announcer is None:
        from numba.core import event

        _announcer = compile_announcer()
        event.register("numba:compile", _announcer)
