"""How a command fails: library errors mapped to one line each and an exit code.

0 success, 1 a design or run that failed on a valid config, 2 a bad config or usage, 130
interrupted.  Every problem is one line on stderr (at most :data:`MAX_LINE` characters); a
traceback reaching the user is a bug.  :func:`guarded` wraps every command of :mod:`poledrone.cli`.
"""

from __future__ import annotations

import errno
import functools
import sys

import typer

from .cli_output import err
from .config.loader import ConfigError

MAX_LINE = 500  # characters of one error line (values inside are cut shorter where they are formatted)


class Exit(Exception):
    """Stop a command with an exit code after printing ``lines`` on stderr."""

    def __init__(self, code: int, lines: list[str]):
        super().__init__("\n".join(lines))
        self.code = code
        self.lines = lines


def fail(code: int, *lines: str) -> None:
    raise Exit(code, list(lines))


def _loaded(module: str, name: str) -> tuple[type[BaseException], ...]:
    """The exception class ``module.name`` if that module was imported, else () (catches nothing).

    An exception of a module never imported cannot have been raised, and importing the
    design (scipy) or the simulator (numba) only to name their errors would make every
    command pay for them.
    """
    mod = sys.modules.get(module)
    return (getattr(mod, name),) if mod is not None else ()


# the system refusing what a valid command asked (space, quota, file size, I/O, open files,
# memory): exit 1 whatever file the error names, as a write that fails half-way does
_REFUSED = frozenset(getattr(errno, name) for name in ("ENOSPC", "EDQUOT", "EFBIG", "EIO", "EMFILE", "ENFILE",
                                                        "ENOMEM") if hasattr(errno, name))


def _os_line(exc: OSError) -> str:
    """One line for an OSError (h5py's messages hold newlines), naming its file if it has one."""
    text = " ".join(str(exc.strerror or exc).split())
    return f"error: {exc.filename}: {text}" if exc.filename else f"error: {text}"


def guarded(fn):
    """Map library errors to one line each and an exit code (0 ok, 1 failed, 2 bad input)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from .shell import command_process

        try:
            with command_process():  # stdout may close under us; SIGTERM is a Ctrl-C
                return fn(*args, **kwargs)
        except Exit as exc:
            lines, code = exc.lines, exc.code
        except ConfigError as exc:
            lines, code = exc.problems, 2
        except _loaded("poledrone.control.errors", "DesignError") as exc:
            lines, code = [f"error: design failed: {exc}"], 1
        except _loaded("poledrone.sim.loop", "SimulationError") as exc:
            lines, code = [f"error: cannot simulate: {exc}"], 1
        except KeyboardInterrupt:
            lines, code = ["interrupted"], 130
        except (typer.Exit, typer.Abort):
            raise
        except (FileExistsError, IsADirectoryError, NotADirectoryError, PermissionError) as exc:
            lines, code = [_os_line(exc)], 2
        except BrokenPipeError:  # `poledrone ... | head`: the reader left; not an error of ours
            sys.stderr.close()
            raise typer.Exit(0) from None
        except OSError as exc:  # a path that cannot be used (2), or the system refusing a write (1): not a bug
            lines, code = [_os_line(exc)], 1 if exc.errno in _REFUSED or not exc.filename else 2
        except Exception as exc:  # a bug: still one line, never a traceback
            lines, code = [f"internal error: {type(exc).__name__}: {' '.join(str(exc).split())}"], 1
        for line in lines:
            err(line if len(line) <= MAX_LINE else f"{line[:MAX_LINE - 1]}... ({len(line)} characters)")
        raise typer.Exit(code)

    return wrapper
