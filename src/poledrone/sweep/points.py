"""A sweep's points, validated once and kept compact: ids and values; configs rebuilt on demand.

:func:`validate_points` applies every grid combination to the base config and validates it,
collecting every problem before anything runs (as ``--set`` overrides would).  What it keeps
per point is only what a sweep needs without the config: the id, the swept values and a
small group number (the batching structure).  The validated config of a point (about 25 kB
of pydantic objects) is not kept: :class:`PointSet` rebuilds it, deterministically and
identically, from the base and the point's values when it is asked for (``points[i].config``),
and :meth:`PointSet.data` gives the mapping that was validated (what a worker's task carries).
So the memory of a plan grows by a few hundred bytes per point, not by its config.
"""

from __future__ import annotations

from typing import Any, Callable, Hashable, Iterator, Sequence

from ..config.loader import ConfigError, Override, design_plant_last, format_value, resolved_dict, validate
from ..config.schema import ExperimentConfig
from .grid import Point, config_id, label

MAX_PROBLEMS = 20


def _overrides(combo: tuple[tuple[str, Any], ...]) -> tuple[Override, ...]:
    return tuple(Override(path=tuple(key.split(".")), value=value, text=f"{key}={format_value(value)}")
                 for key, value in combo)


def _apply(data: dict[str, Any], override: Override) -> dict[str, Any]:
    """``data`` with ``override`` applied, as :func:`~poledrone.config.loader.apply_override` does.

    Only the mappings along the override's path are copied; every other subtree is shared
    with ``data`` (which is never changed), so building a point costs little time or memory.
    """
    out = dict(data)
    node = out
    for i, part in enumerate(override.path[:-1]):
        child = node.get(part)
        if child is None:
            child = {}
        elif not isinstance(child, dict):
            dotted = ".".join(override.path[: i + 1])
            raise ConfigError([f"--set {override.text}: {dotted} is not a mapping"])
        else:
            child = dict(child)
        node[part] = child
        node = child
    last = override.path[-1]
    if last == "kind" and node.get("kind") != override.value:
        node.clear()  # a different kind starts from its own defaults
    node[last] = override.value
    return out


def point_data(base: dict[str, Any], overrides: tuple[Override, ...]) -> dict[str, Any]:
    """The mapping of one point: ``base`` (a resolved config, no ``sweep``) with ``overrides`` applied.

    ``design_plant.*`` on a base without a design plant starts from a copy of ``plant``
    (the design plant defaults to the flown one), the point's ``plant`` values applied first.  Shares unchanged subtrees with ``base``.
    """
    data = base
    for ov in design_plant_last(overrides):
        if ov.path[0] == "design_plant" and "design_plant" not in data:
            data = dict(data)
            data["design_plant"] = data["plant"]  # shared: an override below copies what it changes
        data = _apply(data, ov)
    return data


class PointSet(Sequence[Point]):
    """The distinct points of a sweep, grid order: ids, values and batch groups; configs on demand.

    Attributes
    ----------
    ids : (n,) point ids (:func:`~poledrone.sweep.grid.config_id`)
    values : (n,) ((key, value), ...) per point, axis order
    groups : (n,) index into ``group_keys`` per point
    group_keys : the distinct group keys, in order of first appearance
    designs : (n,) index into ``design_keys`` per point: points with one index fly one design
    design_keys : the distinct design labels, in order of first appearance
    """

    __slots__ = ("_base", "ids", "values", "groups", "group_keys", "designs", "design_keys")

    def __init__(self, base: dict[str, Any], ids: tuple[str, ...], values: tuple[tuple[tuple[str, Any], ...], ...],
                 groups: tuple[int, ...], group_keys: tuple[Hashable, ...], designs: tuple[int, ...] = (),
                 design_keys: tuple[Hashable, ...] = ()):
        self._base = base
        self.ids = ids
        self.values = values
        self.groups = groups
        self.group_keys = group_keys
        self.designs = designs or tuple(range(len(ids)))  # unlabelled: every point its own design
        self.design_keys = design_keys or ids

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        i = range(len(self))[index]  # IndexError, negative indices
        return Point(id=self.ids[i], values=self.values[i], config=self.config(i))

    def __iter__(self) -> Iterator[Point]:
        for i in range(len(self)):
            yield self[i]

    def data(self, i: int) -> dict[str, Any]:
        """The mapping point ``i`` was validated from (shares subtrees with the base: do not modify)."""
        return point_data(self._base, _overrides(self.values[i]))

    def config(self, i: int) -> ExperimentConfig:
        """Point ``i``'s validated config, rebuilt (the same config the plan validated)."""
        return validate(self.data(i), source=f"sweep point {self.ids[i]}")


def validate_points(base: dict[str, Any], combos: Sequence[tuple[tuple[str, Any], ...]], *,
                    group: Callable[[ExperimentConfig, dict], Hashable] = lambda config, resolved: None,
                    design: Callable[[ExperimentConfig, dict], Hashable] | None = None,
                    visit: Callable[[ExperimentConfig], None] = lambda config: None) -> PointSet:
    """Apply each combination to ``base`` (a resolved config, no ``sweep``) and validate it; collect every problem.

    Duplicate points (same id) keep the first occurrence.  ``group(config, resolved)`` labels each
    distinct point (what batches it may share), ``design(config, resolved)`` the design it flies (points
    with equal labels share one; without it, each point its own); both get the point's resolved
    dict too (computed once per point, not to be changed).  ``visit(config)`` sees each distinct point's
    config once (e.g. to collect the table's columns); neither config is kept.

    Raises
    ------
    ConfigError : one line per problem (at most :data:`MAX_PROBLEMS`), naming the point and the key
    """
    ids: list[str] = []
    values: list[tuple[tuple[str, Any], ...]] = []
    groups: list[int] = []
    keys: dict[Hashable, int] = {}
    designs: list[int] = []
    design_keys: dict[Hashable, int] = {}
    seen: set[str] = set()
    problems: list[str] = []
    total = len(combos)
    for index, combo in enumerate(combos):
        overrides = _overrides(combo)
        prefix = f"sweep point {index + 1} of {total} ({label(combo)})"
        try:
            config = validate(point_data(base, overrides), source=prefix, overrides=overrides)
        except ConfigError as exc:
            for line in exc.problems:
                for ov in overrides:
                    line = line.removeprefix(f"--set {ov.text}: ")
                problems.append(line if line.startswith(prefix) else f"{prefix}: {line}")
            continue
        resolved = resolved_dict(config)
        pid = config_id(config, resolved=resolved)
        if pid in seen:
            continue
        seen.add(pid)
        ids.append(pid)
        values.append(tuple(combo))
        groups.append(keys.setdefault(group(config, resolved), len(keys)))
        designs.append(design_keys.setdefault(pid if design is None else design(config, resolved), len(design_keys)))
        visit(config)
    if problems:
        shown = problems[:MAX_PROBLEMS]
        if len(problems) > MAX_PROBLEMS:
            shown.append(f"... and {len(problems) - MAX_PROBLEMS} more problems")
        raise ConfigError(shown)
    return PointSet(base, tuple(ids), tuple(values), tuple(groups), tuple(keys), tuple(designs), tuple(design_keys))

