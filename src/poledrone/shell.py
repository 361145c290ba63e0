"""How a command meets its process: a stdout that may close, SIGTERM, and the exit code.

The exit code is computed from what happened, never from whether anyone still reads
stdout: ``poledrone run far.yaml | true`` must exit 1 and still print its ``error:`` line on
stderr.  :func:`command_process` therefore wraps ``sys.stdout`` so that a reader that left
(EPIPE) silences stdout instead of raising, and makes SIGTERM behave like Ctrl-C
(``KeyboardInterrupt``: exit 130, no partial file).
"""

from __future__ import annotations

import errno
import importlib.machinery
import importlib.util
import os
import signal
import sys
import threading
from contextlib import contextmanager
from typing import Iterator

# numpy submodules that no command uses but scipy imports: its array-API layer copies every
# public name of numpy, and numpy imports its submodules on access (these two: about 60 ms)
UNUSED_MODULES = ("numpy.f2py", "numpy.testing")


class _LazyFinder:
    """A ``sys.meta_path`` finder importing the named modules lazily: the module object at once,
    its code at the first use of one of its attributes (:class:`importlib.util.LazyLoader`)."""

    def __init__(self, names: tuple[str, ...]):
        self.names = frozenset(names)

    def find_spec(self, name, path, target=None):
        if name not in self.names:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return None
        spec.loader = importlib.util.LazyLoader(spec.loader)
        return spec


def process_start(environ=os.environ) -> None:
    """What a command process sets up before anything numeric is imported.

    * :data:`UNUSED_MODULES` load lazily (whoever uses one still gets all of it).
    * OpenBLAS (numpy's and scipy's each) runs single-threaded unless ``OPENBLAS_NUM_THREADS``
      is set: poledrone's matrices are at most a few dozen rows, and a sweep's workers are
      processes already.  Only the console command does this, not the library.
    """
    if not any(isinstance(f, _LazyFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _LazyFinder(UNUSED_MODULES))
    environ.setdefault("OPENBLAS_NUM_THREADS", "1")


class QuietOnClose:
    """A text stream that goes quiet (its descriptor pointed at /dev/null) once its reader has left."""

    def __init__(self, stream):
        self._stream = stream
        self.closed_by_reader = False

    def __getattr__(self, name):
        return getattr(self._stream, name)

    def _gone(self, exc: OSError) -> bool:
        if isinstance(exc, BrokenPipeError) or exc.errno in (errno.EPIPE, errno.EINVAL):
            self.closed_by_reader = True
            _discard(self._stream)
            return True
        return False

    def write(self, text: str) -> int:
        if self.closed_by_reader:
            return len(text)
        try:
            return self._stream.write(text)
        except OSError as exc:
            if self._gone(exc):
                return len(text)
            raise

    def flush(self) -> None:
        if self.closed_by_reader:
            return
        try:
            self._stream.flush()
        except OSError as exc:
            if not self._gone(exc):
                raise


def _discard(stream) -> None:
    """Point a broken pipe's descriptor at /dev/null, so that the flush at exit cannot fail again."""
    try:
        fd = stream.fileno()
        null = os.open(os.devnull, os.O_WRONLY)
    except (AttributeError, OSError, ValueError):
        return
    try:
        os.dup2(null, fd)
    except OSError:
        pass
    finally:
        os.close(null)


# The signals that came during the current command.  Process state by nature (a signal handler
# has nowhere else to write); reset by each command_process.
_SEEN: list[int] = []


def _interrupt(signum, frame) -> None:
    _SEEN.append(signum)
    raise KeyboardInterrupt


def _quiet_interrupts(hook):
    """``sys.unraisablehook`` that drops the report of a KeyboardInterrupt that C code could not
    raise (a Ctrl-C landing in a ctypes callback, e.g. llvmlite's while numba compiles, or in a
    ``__del__``): its traceback would break the one-line promise, and :func:`check_interrupted`
    raises it again.  Anything else goes to ``hook``."""

    def unraisable(report) -> None:
        if isinstance(report.exc_value, KeyboardInterrupt) and _SEEN:
            return
        hook(report)

    return unraisable


def check_interrupted() -> None:
    """Raise KeyboardInterrupt if Ctrl-C or SIGTERM came during this command.

    A third-party ``__del__`` or weakref callback that the interrupt happened to land in
    swallows the KeyboardInterrupt ("Exception ignored in ..."); the record here does not.
    """
    if _SEEN:
        raise KeyboardInterrupt


@contextmanager
def command_process() -> Iterator[None]:
    """Inside: stdout survives its reader leaving; SIGINT and SIGTERM are recorded and raise
    KeyboardInterrupt (main thread only), and one swallowed on the way is raised at the end
    (without the "Exception ignored" traceback Python prints for one it could not raise)."""
    saved_stdout = sys.stdout
    if not isinstance(sys.stdout, QuietOnClose):
        sys.stdout = QuietOnClose(sys.stdout)
    main = threading.current_thread() is threading.main_thread()
    saved = {s: signal.signal(s, _interrupt) for s in (signal.SIGINT, signal.SIGTERM)} if main else {}
    saved_hook = sys.unraisablehook
    sys.unraisablehook = _quiet_interrupts(saved_hook)
    _SEEN.clear()
    try:
        yield
        check_interrupted()
    finally:
        try:
            sys.stdout.flush()
        except OSError:
            pass
        sys.stdout = saved_stdout
        sys.unraisablehook = saved_hook
        for s, handler in saved.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
        _SEEN.clear()
