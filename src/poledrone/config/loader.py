"""Load an :class:`~poledrone.config.ExperimentConfig` from YAML, with ``--set`` overrides.

Every problem becomes one line ``FILE:LINE: key.path: message`` (a :class:`ConfigError`
carries them all).  Reading the YAML (line numbers, duplicate keys, bounded aliases) is
:mod:`poledrone.config.yamlfile`.
``--set key.path=value`` parses ``value`` as YAML and applies it to the *resolved*
config, so a path may address a field the file leaves at its default; setting a
``kind`` to a different value starts that section afresh from its defaults.
"""

from __future__ import annotations

import copy
import difflib
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from .schema import ExperimentConfig
from .errors import MAX_SHOWN, MAX_SHOWN_SET, ConfigError, one_line, clip
from .yamlfile import MAX_NODES, check_expansion, load_bounded, read_yaml

__all__ = ["MAX_NODES", "MAX_SHOWN", "ConfigError", "Override", "apply_override", "check_expansion", "clip",
           "config_from_dict", "format_value", "load_config", "parse_override", "read_yaml", "resolved_dict",
           "validate", "with_overrides"]


@dataclass(frozen=True)
class Override:
    """One ``--set`` item: a dotted key path and its YAML-parsed value."""

    path: tuple[str, ...]
    value: Any
    text: str


def parse_override(text: str) -> Override:
    """Parse ``key.path=value`` (value as YAML)."""
    shown = clip(text, MAX_SHOWN_SET)
    if "=" not in text:
        raise ConfigError([f"--set {shown}: expected key.path=value"])
    key, raw = text.split("=", 1)
    path = tuple(part for part in key.strip().split("."))
    if not key.strip() or any(not part for part in path):
        raise ConfigError([f"--set {shown}: empty key in path"])
    try:
        value = load_bounded(raw, source=f"--set {shown}", path=path) if raw.strip() else None
    except yaml.YAMLError as exc:
        raise ConfigError([f"--set {shown}: value is not valid YAML ({clip(one_line(exc))})"]) from None
    return Override(path=path, value=value, text=text)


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


def _valid_name(text: str) -> bool:
    """Whether ``text`` passes the schema's ``name`` field."""
    try:
        ExperimentConfig.model_validate({"name": text})
    except ValidationError:
        return False
    return True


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
    shown = clip(repr(got) if isinstance(got, str) else str(got))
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
    if kind == "too_long" and ctx.get("field_type") == "Tuple":
        return f"needs {ctx.get('max_length')} values (got {ctx.get('actual_length')})"
    if kind in ("too_short", "too_long"):
        return f"needs {'at least' if kind == 'too_short' else 'at most'} {ctx.get('min_length', ctx.get('max_length'))} items (got {ctx.get('actual_length')})"
    if kind == "value_error":
        return clip(str(err["msg"]).removeprefix("Value error, "), 4 * MAX_SHOWN)
    if kind == "string_pattern_mismatch":
        return f"must be letters, digits, '_', '.' or '-', starting with a letter or digit (got {shown})"
    if kind == "string_type":
        return f"must be a string (got {shown})"
    if kind == "bool_type":
        return f"must be true or false (got {shown})"
    return f"{clip(err['msg'])} (got {shown})" if got is not None and not isinstance(got, dict) else clip(str(err["msg"]))


def format_validation_error(
    exc: ValidationError, *, data: Any, source: str, lines: dict[tuple, int], overrides: tuple[Override, ...] = ()
) -> list[str]:
    """One line per pydantic error: ``source:line: key.path: message``."""
    problems = []
    for err in _explained(exc.errors(), data):
        path = _data_path(tuple(err["loc"]), data)
        message = err["message"] if "message" in err else _message(err)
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
            where = f"--set {clip(best.text, MAX_SHOWN_SET)}"
        else:
            probe = path
            while probe and probe not in lines:
                probe = probe[:-1]
            if probe in lines:
                where = f"{source}:{lines[probe]}"
        problems.append(f"{where}: {dotted}: {message}")
    return problems


def _node_at(data: Any, loc: tuple) -> Any:
    node = data
    for part in _data_path(loc, data):
        node = node[part] if isinstance(node, (dict, list, tuple)) else None
    return node


def _explained(errors: list[dict], data: Any) -> list[dict]:
    """Rewrite pydantic's errors where its own words mislead.

    - items missing from a fixed-length list (``inertia: [1, 2]``): pydantic reports each
      index as a "required key"; one line says how many values are needed instead.
    - an unknown key that is a misspelling of a missing one (``gian`` for ``gain``): one line
      naming both, instead of "unknown key" plus "required key is missing".
    """
    out: list[dict] = []
    short: dict[tuple, dict] = {}
    for err in errors:
        loc = tuple(err["loc"])
        if err["type"] == "missing" and loc and isinstance(loc[-1], int):
            node = _node_at(data, loc[:-1])
            if isinstance(node, (list, tuple)):
                entry = short.get(loc[:-1])
                if entry is None:
                    entry = short[loc[:-1]] = {**err, "loc": loc[:-1], "got": len(node), "need": loc[-1] + 1}
                    out.append(entry)
                entry["need"] = max(entry["need"], loc[-1] + 1)
                entry["message"] = f"needs {entry['need']} values (got {entry['got']})"
                continue
        out.append(err)
    missing = {tuple(e["loc"]): e for e in out if e["type"] == "missing"}
    for err in out:
        loc = tuple(err["loc"])
        if err["type"] != "extra_forbidden" or not loc:
            continue
        siblings = [m[-1] for m in missing if m[:-1] == loc[:-1] and isinstance(m[-1], str)]
        close = difflib.get_close_matches(str(loc[-1]), siblings, n=1, cutoff=0.6)
        if close:
            err["message"] = f"unknown key (did you mean {close[0]}? it is required)"
            del missing[(*loc[:-1], close[0])]
    kept = {id(e) for e in missing.values()}
    return [e for e in out if e["type"] != "missing" or id(e) in kept or "message" in e]


# --------------------------------------------------------------------------- overrides
def design_plant_last(overrides: tuple[Override, ...]) -> tuple[Override, ...]:
    """``overrides`` with the ``design_plant`` ones moved last, each group in its order.

    Keys of different sections are independent, except that a ``design_plant.KEY`` on data
    without a design plant copies ``plant``: applied last, it copies the plant the other
    overrides leave, whatever order they were given in.
    """
    return tuple(sorted(overrides, key=lambda ov: ov.path[0] == "design_plant"))


def apply_override(data: dict[str, Any], override: Override) -> dict[str, Any]:
    """Return a copy of ``data`` with ``override`` applied (intermediate mappings created).

    ``design_plant.KEY`` on data without a design plant starts from a copy of ``plant`` (the
    design plant defaults to the flown one), as a sweep's ``--grid design_plant.KEY`` does
    (:func:`design_plant_last` orders a command's overrides so that it copies the final plant).
    """
    out = copy.deepcopy(data)
    if len(override.path) > 1 and override.path[0] == "design_plant" and out.get("design_plant") is None \
            and isinstance(out.get("plant"), dict):
        out["design_plant"] = copy.deepcopy(out["plant"])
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
    for ov in design_plant_last(parsed):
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
    if "name" not in data:
        if _valid_name(path.stem):
            data["name"] = path.stem
        elif not any(parse_override(text).path == ("name",) for text in overrides):
            # the file has no name key: say where the invalid name came from
            raise ConfigError([f"{path}: name: the run name defaults to the file name, and {clip(repr(path.stem))} "
                               "is not a run name (letters, digits, '_', '.' or '-', starting with a letter or "
                               "digit, at most 128 characters): add a name: key to the file, or rename it"])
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
