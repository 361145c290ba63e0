"""A sweep's folder: owned by one sweep at a time, holding ``metrics.csv`` and ``sweep.yaml``.

:func:`owned_folder` creates the folder and holds an exclusive ``flock`` on ``.sweep.lock``
in it for the sweep's life; a second sweep into the same folder is refused
(:class:`SweepError`, exit 2).  The lock is the kernel's: it dies with its process, so a
killed sweep never blocks a resume.  :func:`prepare_folder` checks that the folder holds this
sweep (or nothing) and lists the points done; :func:`write_spec` records the base config and
the union of the grids run into it.
"""

from __future__ import annotations

import itertools
import json
import os
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import yaml

from ..config.loader import ConfigError, resolved_dict, validate
from ..results.atomic import finish, make_temporary
from ..results.table import all_metrics, iter_rows, read_header
from .grid import config_id, make_axes
from .options import SweepError
from .plan import NOT_METRICS, SweepPlan

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock
    fcntl = None

TABLE_NAME = "metrics.csv"
SWEEP_YAML = "sweep.yaml"
LOCK_NAME = ".sweep.lock"


# --------------------------------------------------------------------------- ownership
@contextmanager
def owned_folder(out_dir: Path) -> Iterator[Path]:
    """Create ``out_dir`` if needed and hold its sweep lock inside the block.

    A folder this call created and that holds nothing but the lock when the block fails
    (a refused resume, an unreachable scheduler) is removed again.

    Raises
    ------
    SweepError : another live sweep holds the folder
    """
    created = not out_dir.exists()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise SweepError([f"--out {out_dir}: exists and is not a folder"]) from None
    lock = out_dir / LOCK_NAME
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
                who = f" (pid {holder})" if holder.isdigit() else ""
                raise SweepError([f"{out_dir} is in use by another sweep{who}: wait for it to end, "
                                  f"or choose another --out"]) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        ok = False
        try:
            yield out_dir
            ok = True
        finally:
            if not ok and created and {p.name for p in out_dir.iterdir()} <= {LOCK_NAME}:
                lock.unlink(missing_ok=True)
                out_dir.rmdir()
    finally:
        os.close(fd)  # releases the lock


# --------------------------------------------------------------------------- spec
def _value_key(value: Any) -> Any:
    """Equality of grid values as points see it (1 == 1.0, but True is not 1)."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return (type(value).__name__, value)
    if isinstance(value, float) or (isinstance(value, int) and abs(value) <= 2 ** 53):
        return ("number", float(value))
    if isinstance(value, int):  # too large to be a float exactly
        return ("number", value)
    if isinstance(value, (list, tuple)):
        return ("list", tuple(_value_key(v) for v in value))
    return ("other", json.dumps(value, sort_keys=True, default=str))


def _union(first: list, second: list) -> list:
    """``first`` then the items of ``second`` it does not hold (by :func:`_value_key`)."""
    seen = {_value_key(v) for v in first}
    out = list(first)
    for v in second:
        if _value_key(v) not in seen:
            seen.add(_value_key(v))
            out.append(v)
    return out


def _combos(grid: dict[str, list], zip_: bool) -> list[tuple]:
    return list(zip(*grid.values()) if zip_ else itertools.product(*grid.values()))


def _stored_grid(spec: Path) -> tuple[dict[str, list], bool] | None:
    """The grid and zip flag of a ``sweep.yaml`` (values expanded), or None if unreadable."""
    try:
        section = yaml.safe_load(spec.read_text(encoding="utf-8"))["sweep"]
        axes = make_axes(section["grid"])
        return {a.key: list(a.values) for a in axes}, bool(section.get("zip", False))
    except (OSError, ValueError, yaml.YAMLError, TypeError, KeyError, AttributeError, ConfigError):
        return None


def merged_grid(plan: SweepPlan, stored: tuple[dict[str, list], bool] | None) -> tuple[dict[str, list], bool]:
    """The grid ``sweep.yaml`` records: the union of the stored grid and this plan's, per path.

    Two products: per path, the stored values then the new ones (the product holds every
    point run).  Two zips: the stored tuples then the new ones.  A product and a zip: every
    point of both as zipped tuples.  Without a stored grid of the same paths: this plan's.
    """
    new = {a.key: list(a.values) for a in plan.axes}
    if stored is None or set(stored[0]) != set(new):
        return new, plan.zip
    old, old_zip = stored
    new = {key: new[key] for key in old}  # the stored path order (the table's)
    if not old_zip and not plan.zip:
        return {key: _union(old[key], new[key]) for key in old}, False
    points = _union(_combos(old, old_zip), _combos(new, plan.zip))
    return {key: [p[i] for p in points] for i, key in enumerate(old)}, True


def write_spec(path: Path, plan: SweepPlan) -> None:
    """Write ``sweep.yaml`` atomically, with an ordinary file's mode (like ``metrics.csv``)."""
    grid, zip_ = merged_grid(plan, _stored_grid(path) if path.exists() else None)
    data = resolved_dict(plan.base)
    data["sweep"] = {"grid": grid, "zip": zip_}
    if plan.monte_carlo:  # the drawn values are stored; the seed records where they came from
        data["sweep"]["seed"] = plan.seed
    from .. import __version__

    text = (f"# poledrone {__version__} sweep: the base config and grid of metrics.csv beside this file.\n"
            f"# Run it again (poledrone sweep {path} --out {path.parent}) to resume or extend it.\n"
            + yaml.safe_dump(data, sort_keys=False))
    tmp = make_temporary(path)
    try:
        tmp.write_text(text, encoding="utf-8")
        finish(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _stored_base_id(spec: Path) -> str | None:
    try:
        data = yaml.safe_load(spec.read_text(encoding="utf-8"))
        data.pop("sweep", None)
        return config_id(validate(data, source=str(spec)))
    except (OSError, ValueError, yaml.YAMLError, AttributeError, ConfigError):
        return None


# --------------------------------------------------------------------------- table
@dataclass(frozen=True)
class Folder:
    """What :func:`prepare_folder` found: the table's columns and the ids already in it."""

    header: tuple[str, ...]
    done: frozenset[str]


def prepare_folder(plan: SweepPlan, out_dir: Path, *, resume: bool) -> Folder:
    """Check that ``out_dir`` holds this sweep (or nothing); return its columns and the ids done.

    A stored table is kept when it has the same swept paths and a column for every metric
    of this sweep (a point with fewer metrics leaves the others empty).

    Raises
    ------
    SweepError : the folder holds a sweep of another base config, other swept paths or
        fewer metric columns, or ``resume`` with nothing to resume
    """
    table, spec = out_dir / TABLE_NAME, out_dir / SWEEP_YAML
    if not table.exists():
        if resume:
            raise SweepError([f"--resume: no sweep to resume in {out_dir} (no {TABLE_NAME})"])
        return Folder(header=plan.header, done=frozenset())
    stored = _stored_base_id(spec) if spec.exists() else None
    if stored != plan.base_id:
        why = "its base config differs" if spec.exists() else f"it has no readable {SWEEP_YAML}"
        raise SweepError([f"{out_dir} holds another sweep ({why}): refusing to mix tables; "
                          f"choose another --out or delete the folder"])
    header = read_header(table)
    if not header:
        return Folder(header=plan.header, done=frozenset())
    metrics = set(all_metrics())
    swept = [c for c in header if c not in NOT_METRICS and c not in metrics]
    if set(swept) != {a.key for a in plan.axes}:
        raise SweepError([f"{table}: columns differ from this sweep's (it sweeps {', '.join(swept) or 'nothing'}, "
                          f"this sweep {', '.join(a.key for a in plan.axes)}): choose another --out"])
    missing = [c for c in plan.header if c not in header]
    if missing:
        raise SweepError([f"{table}: columns differ from this sweep's (no column for {', '.join(missing)}): "
                          f"choose another --out"])
    return Folder(header=header, done=frozenset(row["id"] for row in iter_rows(table)))  # rows read one at a time
