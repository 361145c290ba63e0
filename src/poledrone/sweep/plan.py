"""Planning a sweep: the validated points and the table's columns, before any folder or process.

Every point is validated here, once, before anything runs; the plan keeps each point's id,
values and batch group (:class:`~poledrone.sweep.points.PointSet`), not its config, so its
memory does not grow with the configs of a large sweep.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from ..config.checks import run_warnings
from ..config.loader import ConfigError, resolved_dict
from ..config.schema import ExperimentConfig
from ..config.simulation import SweepConfig
from ..control.margins import SWEEP_MARGINS
from ..results.table import applicable_metrics, columns
from .batch import design_id, design_parts
from .batching import _structure, _structure_parts, same_as_last
from .grid import Axis, config_id, expand, make_axes
from .points import PointSet, validate_points

NOT_METRICS = ("id", "status", "error")
MAX_WARNING_LINES = 5  # a sweep says at most this many warning lines (their numbers differ by point)


@dataclass(frozen=True)
class SweepPlan:
    """The validated points of a sweep and the table they fill.

    Attributes
    ----------
    name : sweep name (the base config's)
    base : base config, ``sweep`` section removed
    base_id : :func:`poledrone.sweep.grid.config_id` of ``base``
    axes, zip : the grid
    seed : the seed random axes were drawn with
    points : one per distinct point, grid order (ids and values kept; ``points[i].config`` rebuilt on demand)
    header : the table's columns
    warnings : each suspicious choice a point makes (:func:`poledrone.config.checks.run_warnings`, the
        warnings ``poledrone run`` gives) and how many distinct points make it, in grid order
    """

    name: str
    base: ExperimentConfig
    base_id: str
    axes: tuple[Axis, ...]
    zip: bool
    seed: int
    points: PointSet
    header: tuple[str, ...]
    warnings: tuple[tuple[str, int], ...] = ()

    @property
    def monte_carlo(self) -> bool:
        """Some axis holds random draws: the sweep ends with a summary."""
        return any(a.drawn for a in self.axes)

    def warning_lines(self) -> tuple[str, ...]:
        """One line per warning: how many of the points make that choice, and the warning; past
        :data:`MAX_WARNING_LINES`, one line counts the rest."""
        total = len(self.points)
        lines = [f"{'every point' if n == total else f'{n} of {total} points'}: {line}" for line, n in self.warnings]
        if len(lines) <= MAX_WARNING_LINES:
            return tuple(lines)
        rest = self.warnings[MAX_WARNING_LINES - 1:]
        return (*lines[:MAX_WARNING_LINES - 1],
                f"... and {len(rest)} more warnings of the kinds above, {sum(n for _, n in rest)} in all")

    @property
    def metric_columns(self) -> tuple[str, ...]:
        """Columns that hold metrics."""
        swept = {a.key for a in self.axes}
        return tuple(c for c in self.header if c not in NOT_METRICS and c not in swept)


def plan_sweep(config: ExperimentConfig, *, grid: Sequence[str] = (), zip_: bool = False,
               seed: int | None = None, margins: bool = False) -> SweepPlan:
    """Expand and validate a sweep: the config's ``sweep`` section plus ``--grid`` options.

    ``seed`` (default ``sweep.seed``) seeds the generator random axes draw from; ``margins``
    adds the design-margin columns (:data:`~poledrone.control.margins.SWEEP_MARGINS`).

    Raises
    ------
    ConfigError : a malformed grid, or any point that does not validate (all listed)
    """
    section = config.sweep or SweepConfig()
    seed = section.seed if seed is None else seed
    if seed < 0:
        raise ConfigError([f"--seed must be >= 0 (got {seed})"])
    axes = make_axes(section.grid, extra=grid, seed=seed)
    base = config.model_copy(update={"sweep": None})
    data = resolved_dict(base)
    data.pop("sweep", None)
    kinds: dict[tuple[str, ...], ExperimentConfig] = {}  # one config per distinct set of metrics: the columns

    warned: dict[str, int] = {}  # warning line -> points that make the choice

    def visit(point: ExperimentConfig) -> None:
        kinds.setdefault(applicable_metrics(point), point)
        for line in run_warnings(point):
            warned[line] = warned.get(line, 0) + 1

    points = validate_points(data, expand(axes, zip_=zip_ or section.zip), group=same_as_last(_structure, _structure_parts),
                             design=same_as_last(design_id, design_parts), visit=visit)
    header = columns([a.key for a in axes], kinds.values(), extra=SWEEP_MARGINS if margins else ())
    return SweepPlan(name=config.name, base=base, base_id=config_id(base), axes=axes,
                     zip=zip_ or section.zip, seed=seed, points=points, header=header, warnings=tuple(warned.items()))
