"""Reading a YAML config safely: line numbers of every key, duplicate keys refused, aliases bounded.

An alias is the node it names, so a composed document stays small even when its expansion
(what the loader, the line walk and the schema would see) is astronomically large (an
"alias bomb"), or infinite (an alias inside the value it names).  :func:`check_expansion`
counts the expanded size on the graph, each node once, before anything expands it.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError, one_line, clip

MAX_NODES = 100_000  # values a YAML document may hold once its aliases are expanded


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


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


def check_expansion(root: yaml.Node | None, *, source: str) -> None:
    """Refuse a document whose aliases refer to themselves or expand past :data:`MAX_NODES` values.

    An alias is the node it names, so the composed graph is small even when its expansion
    (what the loader, the line walk and the schema would see) is astronomically large (an
    "alias bomb"); the expanded size is counted on the graph, each node once.
    """
    if root is None:
        return
    sizes: dict[int, int] = {}
    on_path: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:  # iterative post-order: deep documents must not hit the recursion limit
        node, expanded = stack.pop()
        key = id(node)
        if expanded:
            on_path.discard(key)
            sizes[key] = min(MAX_NODES + 1, 1 + sum(sizes[id(c)] for c in _children(node)))
            continue
        if key in sizes:
            continue
        if key in on_path:
            raise ConfigError([f"{source}:{node.start_mark.line + 1}: a YAML alias refers to a value that "
                               "contains it (a recursive alias): write the value out"])
        on_path.add(key)
        stack.append((node, True))
        for child in _children(node):
            if id(child) in on_path:
                raise ConfigError([f"{source}:{child.start_mark.line + 1}: a YAML alias refers to a value that "
                                   "contains it (a recursive alias): write the value out"])
            if id(child) not in sizes:
                stack.append((child, False))
    if sizes[id(root)] > MAX_NODES:
        raise ConfigError([f"{source}: the YAML aliases expand to more than {MAX_NODES} values: "
                           "refusing to expand them (write the values out)"])


def load_bounded(text: str, *, source: str, path: tuple = ()):
    """Compose (checking the expansion and refusing duplicate keys), then construct the data of one
    YAML document (a ``--set`` value at key ``path``: its problems name ``source`` and the key, no line)."""
    try:
        node = yaml.compose(text, Loader=_Loader)
        check_expansion(node, source=source)
        if node is not None:
            problems: list[str] = []
            _walk(node, path, {}, source, problems, with_lines=False)
            if problems:
                raise ConfigError(problems)
        return _yaml_load(text)
    except RecursionError:
        raise ConfigError([f"{source}: the YAML is nested too deeply"]) from None


# --------------------------------------------------------------------------- YAML
def _walk(node: yaml.Node, path: tuple, lines: dict, source: str, problems: list[str], *,
          with_lines: bool = True) -> None:
    lines.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        seen: dict[Any, int] = {}
        for key_node, value_node in node.value:
            key = key_node.value if isinstance(key_node, yaml.ScalarNode) else str(key_node)
            line = key_node.start_mark.line + 1
            if key in seen:
                dotted = ".".join(str(p) for p in (*path, key))
                problems.append(f"{source}:{line}: {dotted}: duplicate key (first at line {seen[key]})"
                                if with_lines else f"{source}: {dotted}: duplicate key")
                continue
            seen[key] = line
            lines[(*path, key)] = line
            _walk(value_node, (*path, key), lines, source, problems, with_lines=with_lines)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            lines[(*path, i)] = item.start_mark.line + 1
            _walk(item, (*path, i), lines, source, problems, with_lines=with_lines)


def read_yaml(path: Path) -> tuple[dict[str, Any], dict[tuple, int]]:
    """Read a YAML mapping and the line of every key path; raise ConfigError on any problem."""
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError([f"{source}: cannot read ({exc.strerror or exc})"]) from None
    except UnicodeDecodeError as exc:
        what = " (an HDF5 run file?)" if path.suffix in (".h5", ".hdf5") else ""
        raise ConfigError([f"{source}: not a UTF-8 text file{what} (byte {exc.start}): "
                           "a config is a YAML text file"]) from None
    data, lines = parse_yaml(text, source=source)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError([f"{source}:1: the file must hold a mapping of config keys"])
    return data, lines


def parse_yaml(text: str, *, source: str) -> tuple[Any, dict[tuple, int]]:
    """One YAML document (``1e-3`` a number, duplicate keys refused, aliases bounded; None if empty) and
    the line of every key path; raise ConfigError on any problem, each line naming ``source``."""
    try:
        node = yaml.compose(text, Loader=_Loader)
        check_expansion(node, source=source)
        data = _yaml_load(text)
    except RecursionError:
        raise ConfigError([f"{source}: the YAML is nested too deeply"]) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark else source
        raise ConfigError([f"{where}: YAML syntax error: {clip(str(exc.problem or exc))}"]) from None
    except yaml.YAMLError as exc:
        raise ConfigError([f"{source}: YAML error: {clip(one_line(exc))}"]) from None
    lines: dict[tuple, int] = {}
    problems: list[str] = []
    if node is not None:
        _walk(node, (), lines, source, problems)
    if problems:
        raise ConfigError(problems)
    return data, lines


# --------------------------------------------------------------------------- errors
