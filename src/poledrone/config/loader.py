"""Load an :class:`~poledrone.config.ExperimentConfig` from YAML, with ``--set`` overrides.

Every problem becomes one line ``FILE:LINE: key.path: message`` (a :class:`ConfigError`
carries them all).  Duplicate keys are errors (PyYAML would keep the last silently).
``--set key.path=value`` parses ``value`` as YAML and applies it to the *resolved*
config, so a path may address a field the file leaves at its default; setting a
``kind`` to a different value starts that section afresh from its defaults.
"""

from __future__ import annotations

import copy
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from .schema import ExperimentConfig


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e-3`` (no dot) as a float, as YAML 1.2 does."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)


def _yaml_load(text: str):
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass


class ConfigError(Exception):
    """A config that cannot be used; ``problems`` holds one line per problem."""

    def __init__(self, problems: list[str]):
        super().__init__("\n".join(problems))
        self.problems = problems


@dataclass(frozen=True)
class Override:
    """One ``--set`` item: a dotted key path and its YAML-parsed value."""

    path: tuple[str, ...]
    value: Any
    text: str


def parse_override(text: str) -> Override:
    """Parse ``key.path=value`` (value as YAML)."""
    if "=" not in text:
        raise ConfigError([f"--set {text}: expected key.path=value"])
    key, raw = text.split("=", 1)
    path = tuple(part for part in key.strip().split("."))
    if not key.strip() or any(not part for part in path):
        raise ConfigError([f"--set {text}: empty key in path"])
    try:
        value = _yaml_load(raw) if raw.strip() else None
    except yaml.YAMLError as exc:
        raise ConfigError([f"--set {text}: value is not valid YAML ({_one_line(exc)})"]) from None
    return Override(path=path, value=value, text=text)


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


# --------------------------------------------------------------------------- YAML
def _walk(node: yaml.Node, path: tuple, lines: dict, source: str, problems: list[str]) -> None:
    lines.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        seen: dict[Any, int] = {}
        for key_node, value_node in node.value:
            key = key_node.value if isinstance(key_node, yaml.ScalarNode) else str(key_node)
            line = key_node.start_mark.line + 1
            if key in seen:
                dotted = ".".join(str(p) for p in (*path, key))
                problems.append(f"{source}:{line}: {dotted}: duplicate key (first at line {seen[key]})")
                continue
            seen[key] = line
            lines[(*path, key)] = line
            _walk(value_node, (*path, key), lines, source, problems)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            lines[(*path, i)] = item.start_mark.line + 1
            _walk(item, (*path, i), lines, source, problems)


def read_yaml(path: Path) -> tuple[dict[str, Any], dict[tuple, int]]:
    """Read a YAML mapping and the line of every key path; raise ConfigError on any problem."""
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError([f"{source}: cannot read ({exc.strerror or exc})"]) from None
    try:
        node = yaml.compose(text, Loader=_Loader)
        data = _yaml_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark else source
        raise ConfigError([f"{where}: YAML syntax error: {exc.problem or exc}"]) from None
    except yaml.YAMLError as exc:
        raise ConfigError([f"{source}: YAML error: {_one_line(exc)}"]) from None
    lines: dict[tuple, int] = {}
    problems: list[str] = []
    if node is not None:
        _walk(node, (), lines, source, problems)
    if problems:
        raise ConfigError(problems)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError([f"{source}:1: the file must hold a mapping of config keys"])
    return data, lines


# --------------------------------------------------------------------------- errors
def _data_path(loc: tuple, data: Any) -> tuple:
    """Drop pydantic's union tags from an error location by walking the data."""
    path: list = []
    node = data
    for i, part in enumerate(loc):
        if i + 1 < len(loc) and loc[i + 1] == part:
            continue  # a union tag named like the field it selects ('tf', 'tf')
        if isinstance(node, dict) and part in node:
            path.append(part)
            node = node[part]
        elif isinstance(node, (list, tuple)) and isinstance(part, int) and 0 <= part < len(node):
            path.append(part)
            node = node[part]
        elif i == len(loc) - 1 and isinstance(node, dict):
            path.append(part)  # a missing or unknown key
        # otherwise: a union tag such as 'fslqr' or 'number' -- skip it
    return tuple(path)


_RELATIVE_KEY = re.compile(r"^[a-z_][a-z0-9_]*(\.[a-z_][a-z0-9_]*)*$")


def _known_keys(data: Any, path: tuple) -> set:
    node = data
    for part in path:
        node = node.get(part) if isinstance(node, dict) else None
    return set(node) if isinstance(node, dict) else set()


def _message(err: dict) -> str:
    kind = err["type"]
    ctx = err.get("ctx", {})
    got = err.get("input")
    shown = repr(got) if isinstance(got, str) else got
    if kind == "greater_than":
        return f"must be > {ctx['gt']} (got {shown})"
    if kind == "greater_than_equal":
        return f"must be >= {ctx['ge']} (got {shown})"
    if kind == "less_than":
        return f"must be < {ctx['lt']} (got {shown})"
    if kind == "less_than_equal":
        return f"must be <= {ctx['le']} (got {shown})"
    if kind == "finite_number":
        return f"must be a finite number (got {shown})"
    if kind in ("float_type", "float_parsing", "int_type", "int_from_float"):
        what = "an integer" if kind.startswith("int") else "a number"
        return f"must be {what} (got {shown})"
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "required key is missing"
    if kind == "literal_error":
        return f"must be one of {ctx.get('expected')} (got {shown})"
    if kind in ("too_short", "too_long"):
        return f"needs {'at least' if kind == 'too_short' else 'at most'} {ctx.get('min_length', ctx.get('max_length'))} items (got {ctx.get('actual_length')})"
    if kind == "value_error":
        return str(err["msg"]).removeprefix("Value error, ")
    if kind == "string_pattern_mismatch":
        return f"must be letters, digits, '_', '.' or '-', starting with a letter or digit (got {shown})"
    if kind == "string_type":
        return f"must be a string (got {shown})"
    if kind == "bool_type":
        return f"must be true or false (got {shown})"
    return f"{err['msg']} (got {shown})" if got is not None and not isinstance(got, dict) else str(err["msg"])


def format_validation_error(
    exc: ValidationError, *, data: Any, source: str, lines: dict[tuple, int], overrides: tuple[Override, ...] = ()
) -> list[str]:
    """One line per pydantic error: ``source:line: key.path: message``."""
    problems = []
    for err in exc.errors():
        path = _data_path(tuple(err["loc"]), data)
        message = _message(err)
        # a cross-field check names its key relative to the model: "duration: must be ..."
        head, sep, rest = message.partition(": ")
        if sep and err["type"] == "value_error" and _RELATIVE_KEY.match(head):
            sub = tuple(head.split("."))
            node = data
            for part in path + sub:
                node = node.get(part) if isinstance(node, dict) else None
            if node is not None or sub[-1] in _known_keys(data, path + sub[:-1]):
                path, message = path + sub, rest
        dotted = ".".join(str(p) for p in path) or "(top level)"
        where = source
        if overrides:
            # the config was valid before the overrides, so one of them caused this:
            # the last one sharing the longest key prefix with the error
            def shared(ov: Override) -> int:
                k = 0
                while k < min(len(ov.path), len(path)) and ov.path[k] == path[k]:
                    k += 1
                return k

            best = max(reversed(overrides), key=shared)
            where = f"--set {best.text}"
        else:
            probe = path
            while probe and probe not in lines:
                probe = probe[:-1]
            if probe in lines:
                where = f"{source}:{lines[probe]}"
        problems.append(f"{where}: {dotted}: {message}")
    return problems


# --------------------------------------------------------------------------- overrides
def apply_override(data: dict[str, Any], override: Override) -> dict[str, Any]:
    """Return a copy of ``data`` with ``override`` applied (intermediate mappings created)."""
    out = copy.deepcopy(data)
    node: Any = out
    for i, part in enumerate(override.path[:-1]):
        child = node.get(part) if isinstance(node, dict) else None
        if child is None:
            child = {}
            node[part] = child
        elif not isinstance(child, dict):
            dotted = ".".join(override.path[: i + 1])
            raise ConfigError([f"--set {override.text}: {dotted} is not a mapping"])
        node = child
    last = override.path[-1]
    if last == "kind" and isinstance(node, dict) and node.get("kind") != override.value:
        node.clear()  # a different kind starts from its own defaults
    node[last] = override.value
    return out


def validate(
    data: dict[str, Any], *, source: str, lines: dict[tuple, int] | None = None, overrides: tuple[Override, ...] = ()
) -> ExperimentConfig:
    """Validate a mapping; raise ConfigError with one line per problem."""
    try:
        return ExperimentConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(
            format_validation_error(exc, data=data, source=source, lines=lines or {}, overrides=overrides)
        ) from None


def resolved_dict(config: ExperimentConfig) -> dict[str, Any]:
    """The fully resolved config as plain YAML/JSON-able data (tuples become lists)."""
    return config.model_dump(mode="json", exclude_none=True)


def with_overrides(
    config: ExperimentConfig, overrides: tuple[str, ...] | list[str], *, source: str
) -> ExperimentConfig:
    """Apply ``key.path=value`` overrides, in order, to the resolved config and re-validate."""
    parsed = tuple(parse_override(text) for text in overrides)
    if not parsed:
        return config
    resolved = resolved_dict(config)
    for ov in parsed:
        resolved = apply_override(resolved, ov)
    return validate(resolved, source=source, overrides=parsed)


def load_config(path: str | Path, *, overrides: tuple[str, ...] | list[str] = ()) -> ExperimentConfig:
    """Load a YAML config, validate it, apply ``--set`` overrides and re-validate.

    Parameters
    ----------
    path : config file (YAML); ``name`` defaults to the file's stem.
    overrides : ``key.path=value`` strings (value parsed as YAML).
    """
    path = Path(path)
    data, lines = read_yaml(path)
    data.setdefault("name", path.stem)
    config = validate(data, source=str(path), lines=lines)
    return with_overrides(config, overrides, source=str(path))


def config_from_dict(
    data: dict[str, Any], *, overrides: tuple[str, ...] | list[str] = (), source: str = "<config>"
) -> ExperimentConfig:
    """Validate an in-memory mapping (tests, sweeps), then apply overrides."""
    config = validate(copy.deepcopy(data), source=source)
    return with_overrides(config, overrides, source=source)


def format_value(value: Any) -> str:
    """A swept value as it appears in the table and in messages (lists as JSON)."""
    if isinstance(value, str):
        return value
    if isinstance(value, float):
        return repr(value)
    return json.dumps(value)
