"""How a command meets its process: a stdout that may close, SIGTERM, and the exit code.

The exit code is computed from what happened, never from whether anyone still reads
stdout: ``poledrone run far.yaml | true`` must exit 1 and still print its ``error:`` line on
stderr.  :func:`command_process` therefore wraps ``sys.stdout`` so that a reader that left
(EPIPE) silences stdout instead of raising, and makes SIGTERM behave like Ctrl-C
(``KeyboardInterrupt``: exit 130, no partial file).
"""

from __future__ import annotations

import errno
import os
import signal
import sys
import threading
from contextlib import contextmanager
from typing import Iterator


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


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


@contextmanager
def command_process() -> Iterator[None]:
    """Inside: stdout survives its reader leaving, and SIGTERM is a Ctrl-C (main thread only)."""
    saved_stdout = sys.stdout
    if not isinstance(sys.stdout, QuietOnClose):
        sys.stdout = QuietOnClose(sys.stdout)
    main = threading.current_thread() is threading.main_thread()
    saved_term = signal.signal(signal.SIGTERM, _interrupt) if main else None
    try:
        yield
    finally:
        try:
            sys.stdout.flush()
        except OSError:
            pass
        sys.stdout = saved_stdout
        if main:
            signal.signal(signal.SIGTERM, saved_term if saved_term is not None else signal.SIG_DFL)
