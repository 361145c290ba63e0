"""Files written atomically: a temporary file beside the target, renamed into place once complete.

A temporary file is named ``.<name>.<host>-<pid>.<random>.tmp``: the process that writes it is
named in it, so a later writer into the same folder can prove a temporary file dead (its
process no longer exists on this host: a ``kill -9`` or a power cut left it) and remove it
(:func:`remove_dead_temporaries`).  A file of a live process, or of another host (a shared
filesystem), is never touched.
"""

from __future__ import annotations

import errno
import os
import re
import socket
import tempfile
from pathlib import Path

_HOST = re.sub(r"[^A-Za-z0-9_-]", "_", socket.gethostname())[:64] or "host"
_TEMP = re.compile(r"^\..+\.(?P<host>[A-Za-z0-9_-]+)-(?P<pid>[0-9]+)\.[^.]+\.tmp$")


def ordinary_mode() -> int:
    """The mode a plain ``open()`` would give a new file under the current umask (e.g. 0644)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def make_temporary(path: Path) -> Path:
    """An empty temporary file for ``path``, in its folder, named after this host and process.

    A folder where no file can be made raises the OSError with ``path`` as its file name (the
    path the caller asked for), not the temporary name, which means nothing to a user.
    """
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{_HOST}-{os.getpid()}.", suffix=".tmp")
    except OSError as exc:
        if exc.errno is None:
            raise
        raise type(exc)(exc.errno, exc.strerror, str(path)) from exc
    os.close(fd)
    return Path(tmp)


def finish(tmp: Path, path: Path) -> None:
    """Give ``tmp`` an ordinary file's mode (mkstemp makes 0600) and rename it to ``path``."""
    os.chmod(tmp, ordinary_mode())
    os.replace(tmp, path)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def remove_dead_temporaries(folder: Path) -> list[Path]:
    """Remove the temporary files in ``folder`` whose writing process is gone; returns them."""
    removed = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for entry in entries:
        m = _TEMP.match(entry.name)
        if m is None or m["host"] != _HOST or int(m["pid"]) == os.getpid() or _alive(int(m["pid"])):
            continue
        try:
            entry.unlink()
            removed.append(entry)
        except OSError:
            pass
    return removed


def check_file_path(path: Path) -> None:
    """Raise IsADirectoryError if ``path``, meant for a file, is a folder."""
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder: give the run file's path (e.g. DIR/NAME.h5)", str(path))
