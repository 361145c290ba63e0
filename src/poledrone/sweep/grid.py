"""Sweep grids: value lists, range forms, product/zip expansion, validated and hashed points.

A grid maps config key paths (``controller.state_weights.x.resonator.gain``) to values.
Values are a list (YAML) or a string: a comma list parsed as YAML
(``0.5,0.6`` or ``[-1,-2,-5,-12],[-10,-20,-50,-120]``), ``linspace(a, b, n)``,
``logspace(a, b, n)`` (``10**a`` to ``10**b``, as numpy) or ``range(start, stop, step)``
(stop excluded, floats allowed), or a random form (``uniform``, ``normal``, ``lognormal``,
``truncnormal``: :mod:`poledrone.sweep.sampling`) drawn from the sweep's seeded generator.
``linspace`` and ``range`` give ints when all their
arguments are integers and so is every value (``noise.seed=linspace(1, 3, 3)``).  Several
paths make the Cartesian product (first path slowest); ``zip`` pairs them instead.  At most
:data:`MAX_VALUES` values per path and :data:`MAX_POINTS` points per sweep (counted before
anything is expanded); ``name`` and ``sweep`` cannot be swept (they are not part of an id).

Every point is the base config with its values applied like ``--set`` overrides and is
validated on its own; all problems are collected and raised together before anything
runs (:func:`poledrone.sweep.points.validate_points`).  A point is identified by
:func:`config_id`, a hash of its canonical resolved config (``name`` and ``sweep`` left
out), so ``1`` and ``1.0`` are the same point.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import numpy as np

from ..config.schema import ExperimentConfig
from ..config.errors import MAX_SHOWN_SET, clip
from ..config.loader import ConfigError, format_value, parse_override, resolved_dict
from .sampling import RANDOM_FORM, draw

ID_LENGTH = 12
MAX_VALUES = 100_000  # per swept path
MAX_POINTS = 100_000  # per sweep (grid combinations, before duplicates are merged)
NOT_SWEPT = ("name", "sweep")  # left out of a point's id: sweeping them would merge points
_FORM = re.compile(r"^\s*(linspace|logspace|range)\s*\((.*)\)\s*$", re.IGNORECASE | re.DOTALL)


@dataclass(frozen=True)
class Axis:
    """One swept key path and its values (in order)."""

    path: tuple[str, ...]
    values: tuple[Any, ...]
    drawn: bool = False  # the values are random draws (a Monte Carlo axis)

    @property
    def key(self) -> str:
        """The dotted path, also the column name in ``metrics.csv``."""
        return ".".join(self.path)


@dataclass(frozen=True)
class Point:
    """One validated sweep point.

    Attributes
    ----------
    id : :func:`config_id` of ``config``
    values : ((key, value), ...) in axis order
    config : the point's validated config (no ``sweep`` section)
    """

    id: str
    values: tuple[tuple[str, Any], ...]
    config: ExperimentConfig

    def label(self) -> str:
        """``key=value, ...`` for messages."""
        return label(self.values)


def label(values: Iterable[tuple[str, Any]]) -> str:
    """``key=value, ...`` of a point's ((key, value), ...), as in messages and progress lines."""
    return ", ".join(f"{k}={format_value(v)}" for k, v in values)


def _round(value: float) -> float:
    """Drop float noise from generated values (0.30000000000000004 -> 0.3)."""
    return float(f"{value:.12g}")


def _numbers(text: str, args: str, count: tuple[int, ...]) -> list[float]:
    parts = [p.strip() for p in args.split(",")]
    if len(parts) not in count or any(not p for p in parts):
        want = " or ".join(str(c) for c in count)
        raise ConfigError([f"{text}: expected {want} comma-separated numbers"])
    try:
        nums = [float(p) for p in parts]
    except ValueError:
        raise ConfigError([f"{text}: arguments must be numbers"]) from None
    if not all(math.isfinite(v) for v in nums):
        raise ConfigError([f"{text}: arguments must be finite numbers"])
    return nums


def _too_many(text: str, n: float) -> ConfigError:
    if not math.isfinite(n):
        return ConfigError([f"{text}: more values than the {MAX_VALUES} allowed per path"])
    shown = f"{n:.0f}" if n < 1e15 else f"{n:.3g}"
    return ConfigError([f"{text}: {shown} values, more than the {MAX_VALUES} allowed per path"])


def _range_form(text: str, kind: str, args: str) -> list[Any]:
    if kind == "range":
        nums = _numbers(text, args, (1, 2, 3))
        start, stop, step = (0.0, nums[0], 1.0) if len(nums) == 1 else (nums[0], nums[1], nums[2] if len(nums) == 3 else 1.0)
        if step == 0:
            raise ConfigError([f"{text}: step must be nonzero"])
        count = (stop - start) / step - 1e-9  # counted before anything is built: range(0, 1, 1e-9)
        if not math.isfinite(count) or count > MAX_VALUES:
            raise _too_many(text, math.ceil(count) if math.isfinite(count) else math.inf)
        n = max(0, math.ceil(count))
        if n == 0:
            raise ConfigError([f"{text}: gives no values"])
        if all(float(v).is_integer() for v in (start, stop, step)):
            first, by = int(start), int(step)  # exact, also beyond 2**53
            return [first + i * by for i in range(n)]
        return _finite(text, [_round(start + i * step) for i in range(n)])
    a, b, n = _numbers(text, args, (3,))
    if not n.is_integer() or n < 1:
        raise ConfigError([f"{text}: the number of values must be a positive integer (got {n:g})"])
    if n > MAX_VALUES:
        raise _too_many(text, n)
    n = int(n)
    if kind == "linspace" and a.is_integer() and b.is_integer() and (n == 1 or (int(b) - int(a)) % (n - 1) == 0):
        first, by = int(a), (int(b) - int(a)) // max(n - 1, 1)  # every value integral: ints
        return [first + i * by for i in range(n)]
    fn = np.linspace if kind == "linspace" else np.logspace
    with np.errstate(over="ignore"):
        return _finite(text, [_round(float(v)) for v in fn(a, b, n)])


def _finite(text: str, values: list[float]) -> list[float]:
    if not all(math.isfinite(v) for v in values):
        raise ConfigError([f"{text}: gives values that are not finite numbers"])
    return values


def is_random(text: str) -> bool:
    """Whether a values string is a random form (``uniform(...)`` etc.)."""
    return bool(RANDOM_FORM.match(text))


def parse_values(text: str, *, where: str = "", rng: np.random.Generator | None = None) -> list[Any]:
    """Expand a values string: a comma list (YAML), ``linspace``, ``logspace``, ``range`` or a random form.

    Parameters
    ----------
    text : the values, e.g. ``"100,200"``, ``"linspace(100, 800, 16)"``, ``"uniform(0.4, 0.6, 200)"``
    where : prefix for error messages (e.g. ``--grid plant.mass=...``)
    rng : the generator random forms draw from (default: a fresh ``default_rng(0)``)

    Returns
    -------
    values : list, never empty

    Raises
    ------
    ConfigError : a malformed form or an empty list
    """
    where = where or text
    match = _FORM.match(text)
    if match:
        return _range_form(where, match.group(1).lower(), match.group(2))
    match = RANDOM_FORM.match(text)
    if match:
        return draw(where, match.group(1), match.group(2), rng=rng if rng is not None else np.random.default_rng(0),
                    max_values=MAX_VALUES)
    if not text.strip():
        raise ConfigError([f"{where}: no values"])
    try:  # the YAML rules of --set (1e-3 is a number)
        values = parse_override(f"values=[{text}]").value
    except ConfigError as exc:
        problem = exc.problems[0]
        detail = problem[problem.index("]: ") + 3:] if "]: " in problem else problem.split(": ", 1)[-1]
        detail = detail.removeprefix("value is not valid YAML (").removesuffix(")")
        raise ConfigError([f"{where}: values are not a valid YAML list ({detail})"]) from None
    if len(values) > MAX_VALUES:
        raise _too_many(where, len(values))
    return values


def parse_grid_option(text: str, *, rng: np.random.Generator | None = None) -> tuple[str, list[Any]]:
    """Parse one ``--grid PATH=VALUES`` option into (dotted path, values)."""
    shown = f"--grid {clip(text, MAX_SHOWN_SET)}"
    if "=" not in text:
        raise ConfigError([f"{shown}: expected PATH=VALUES"])
    key, raw = text.split("=", 1)
    key = key.strip()
    return _check_key(key, shown), parse_values(raw, where=shown, rng=rng)


def _check_key(key: str, where: str) -> str:
    if not key or any(not part for part in key.split(".")):
        raise ConfigError([f"{where}: empty key in path"])
    top = key.split(".")[0]
    if top in NOT_SWEPT:
        raise ConfigError([f"{where}: '{top}' cannot be swept (it is not part of a point's id, so the points "
                           f"would merge)"])
    return key


def make_axes(grid: Mapping[str, Any], *, extra: Iterable[str] = (), seed: int = 0) -> tuple[Axis, ...]:
    """Axes from a ``sweep.grid`` mapping plus ``--grid`` options (which win on the same path).

    Random forms draw, in this order, from one ``numpy.random.default_rng(seed)``.
    """
    rng = np.random.default_rng(seed)
    entries: dict[str, tuple[list[Any], bool]] = {}
    for key, spec in grid.items():
        where = f"sweep.grid.{key}"
        _check_key(key, where)
        values = parse_values(spec, where=where, rng=rng) if isinstance(spec, str) else list(spec)
        if not values:
            raise ConfigError([f"{where}: no values"])
        if len(values) > MAX_VALUES:
            raise _too_many(where, len(values))
        entries[key] = (values, isinstance(spec, str) and is_random(spec))
    for text in extra:
        key, values = parse_grid_option(text, rng=rng)
        entries[key] = (values, is_random(text.split("=", 1)[1]))
    return tuple(Axis(path=tuple(key.split(".")), values=tuple(values), drawn=drawn)
                 for key, (values, drawn) in entries.items())


def expand(axes: tuple[Axis, ...], *, zip_: bool = False) -> list[tuple[tuple[str, Any], ...]]:
    """The grid's combinations, each ((key, value), ...) in axis order.

    Raises
    ------
    ConfigError : no axes, ``zip_`` with axes of different lengths, or more than
        :data:`MAX_POINTS` combinations (counted before expanding)
    """
    if not axes:
        raise ConfigError(["sweep: the grid is empty (give --grid PATH=VALUES or a sweep.grid section)"])
    keys = [a.key for a in axes]
    if zip_:
        lengths = {a.key: len(a.values) for a in axes}
        if len(set(lengths.values())) != 1:
            shown = ", ".join(f"{k}: {n}" for k, n in lengths.items())
            raise ConfigError([f"--zip: every grid path needs the same number of values (got {shown})"])
        count = len(axes[0].values)
        combos = zip(*(a.values for a in axes))
    else:
        count = math.prod(len(a.values) for a in axes)
        combos = itertools.product(*(a.values for a in axes))
    if count > MAX_POINTS:
        shown = " x ".join(str(len(a.values)) for a in axes)
        raise ConfigError([f"sweep: the grid has {count} points ({shown}), more than the {MAX_POINTS} allowed"])
    return [tuple(zip(keys, combo)) for combo in combos]


def canonical(config: ExperimentConfig, *, resolved: dict[str, Any] | None = None) -> dict[str, Any]:
    """The resolved config that identifies an experiment: ``name`` and ``sweep`` removed
    (``resolved``: :func:`~poledrone.config.loader.resolved_dict` of ``config``, if at hand; not changed)."""
    data = resolved_dict(config) if resolved is None else resolved
    return {k: v for k, v in data.items() if k not in ("name", "sweep")}


def config_id(config: ExperimentConfig, *, resolved: dict[str, Any] | None = None) -> str:
    """Stable short hash of :func:`canonical` (sha256 of its sorted JSON)."""
    text = json.dumps(canonical(config, resolved=resolved), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:ID_LENGTH]

