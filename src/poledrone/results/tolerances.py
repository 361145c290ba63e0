"""Per-metric tolerances and directions of ``poledrone compare`` (and a sweep's ranking).

The packaged ``poledrone/data/tolerances.yaml`` holds a ``default`` entry and one per metric
(exact names or fnmatch patterns), each of ``atol``, ``rtol`` and ``direction``;
:func:`load_tolerances` merges a user's file over it and :meth:`Tolerances.for_metric` gives one
metric's :class:`Tolerance`.  A file that cannot be used is a :class:`CompareError`, every
problem one line.
"""

from __future__ import annotations

import fnmatch
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from ..config.loader import ConfigError, clip
from ..config.yamlfile import parse_yaml

DIRECTIONS = ("lower", "higher", "closer_to_zero", "equal", "info")
TOLERANCE_KEYS = ("atol", "rtol", "direction")


class CompareError(ConfigError):
    """Input that cannot be compared (unreadable, malformed, no common rows): exit 2."""


@dataclass(frozen=True)
class Tolerance:
    """|new - base| <= atol + rtol |base| is unchanged; ``direction`` judges the rest."""

    atol: float
    rtol: float
    direction: str

    def within(self, base: float, new: float) -> bool:
        """Whether ``new`` equals ``base`` within the tolerance (equal infinities count)."""
        if base == new:
            return True
        if not (math.isfinite(base) and math.isfinite(new)):
            return False  # an infinity equals only itself; atol + rtol * inf would accept anything
        return abs(new - base) <= self.atol + self.rtol * abs(base)


@dataclass(frozen=True)
class Tolerances:
    """Layers of entries, most specific first; :meth:`for_metric` merges them."""

    default: dict[str, Any]
    layers: tuple[dict[str, dict[str, Any]], ...]
    sources: tuple[str, ...]

    def for_metric(self, name: str) -> Tolerance:
        """The tolerance of ``name``: override entries, then packaged ones, then ``default``."""
        merged = dict(self.default)
        for layer in reversed(self.layers):
            patterns = [v for k, v in layer.items() if k != name and _is_pattern(k) and fnmatch.fnmatchcase(name, k)]
            if patterns:
                merged.update(patterns[0])
            if name in layer:
                merged.update(layer[name])
        return Tolerance(atol=float(merged["atol"]), rtol=float(merged["rtol"]), direction=merged["direction"])


def _is_pattern(key: str) -> bool:
    return any(ch in key for ch in "*?[")


def _entry_problems(entry: Any, where: str) -> list[str]:
    """Every problem of one tolerance entry (none: it is valid)."""
    if not isinstance(entry, dict):
        return [f"{where}: expected a mapping of atol, rtol, direction"]
    problems = []
    for key, value in entry.items():
        if key not in TOLERANCE_KEYS:
            problems.append(f"{where}.{key}: unknown key (use {', '.join(TOLERANCE_KEYS)})")
        elif key == "direction" and value not in DIRECTIONS:
            problems.append(f"{where}.direction: must be one of {', '.join(DIRECTIONS)} (got {clip(repr(value))})")
        elif key != "direction" and (isinstance(value, bool) or not isinstance(value, (int, float))
                                     or not math.isfinite(value) or value < 0):
            problems.append(f"{where}.{key}: must be a number >= 0 (got {clip(repr(value))})")
    return problems


def _parse_tolerances(text: str, source: str) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """The ``default`` and ``metrics`` entries of a tolerances file; every problem reported at once."""
    try:  # the configs' YAML: 1e-3 is a number, a duplicate key an error
        data = parse_yaml(text, source=source)[0] or {}
    except ConfigError as exc:
        raise CompareError([p.replace(": YAML syntax error: ", ": not valid YAML: ", 1) for p in exc.problems]) from None
    if not isinstance(data, dict):
        raise CompareError([f"{source}: expected a mapping with 'default' and 'metrics'"])
    problems = [f"{source}: {clip(str(k))}: unknown key (use default, metrics)" for k in data
                if k not in ("default", "metrics")]
    default = data.get("default", {})
    problems += _entry_problems(default, f"{source}: default")
    metrics = data.get("metrics", {}) or {}
    if not isinstance(metrics, dict):
        problems.append(f"{source}: metrics: expected a mapping of metric name to tolerance")
        metrics = {}
    for k, v in metrics.items():
        problems += _entry_problems(v, f"{source}: metrics.{clip(str(k))}")
    if problems:
        raise CompareError(problems)
    return dict(default), {str(k): dict(v) for k, v in metrics.items()}


def load_tolerances(path: str | Path | None = None) -> Tolerances:
    """The packaged tolerances, with ``path``'s entries merged over them.

    Raises
    ------
    CompareError : an unreadable or malformed file
    """
    packaged = resources.files("poledrone").joinpath("data/tolerances.yaml")
    default, metrics = _parse_tolerances(packaged.read_text(encoding="utf-8"), "poledrone/data/tolerances.yaml")
    layers = [metrics]
    sources = ["packaged defaults"]
    if path is not None:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise CompareError([f"--tolerances {path}: cannot read ({exc.strerror or exc})"]) from None
        except UnicodeDecodeError:
            raise CompareError([f"--tolerances {path}: not a UTF-8 text file"]) from None
        user_default, user_metrics = _parse_tolerances(text, str(path))
        default = {**default, **user_default}
        layers.insert(0, user_metrics)  # for_metric layers them: the user's entries (exact or pattern) win
        sources.append(str(path))
    missing = [k for k in TOLERANCE_KEYS if k not in default]
    if missing:
        raise CompareError([f"tolerances: default lacks {', '.join(missing)}"])
    return Tolerances(default=default, layers=tuple(layers), sources=tuple(sources))
