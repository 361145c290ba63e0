"""The sweep's side of batching: which points go together, and the designs they share.

:func:`make_batches` groups points whose loops very likely share their structure (controller
shape, observer, reference, dt, duration, noise layout: :func:`_structure`) and cuts each group
into batches of at most :data:`MAX_BATCH` points; :class:`Batches` builds them one at a time, as
they are submitted.  A design that points of two or more batches fly (a Monte Carlo over the
flown plant) is computed here once and sent with each of those batches
(:attr:`~poledrone.sweep.batch.Batch.designs`); the worker side is :mod:`poledrone.sweep.batch`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from ..config.loader import resolved_dict
from ..config.schema import ExperimentConfig
from .batch import Batch, Task, design_point

MAX_BATCH = 32  # points per batch that keeps traces: 32 lanes measured 10-20 % faster per run than 16, 64 slower (caches)
MAX_BATCH_UNTRACED = 64  # without traces (no logs to stream through the caches): 64 lanes 5-15 % faster than 32
MAX_SHARED = 64  # designs held for later batches at a time (about 37 kB each); past it, workers design


def _shape(value: Any) -> Any:
    """A config subtree with numbers blanked: what decides the loop's matrix shapes."""
    if isinstance(value, dict):
        return {k: _shape(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_shape(v) for v in value]
    return 0 if isinstance(value, (int, float)) and not isinstance(value, bool) else value


def _structure_parts(config: ExperimentConfig, resolved: dict[str, Any]) -> list:
    """What :func:`_structure` reads of a point (comparable with ==)."""
    sim = config.simulation
    noise = {k: v.sample_time for k, v in config.noise.signals.items()}
    return [resolved["controller"], "observer" in resolved, resolved["reference"], sim.dt, sim.duration, noise]


def _structure(config: ExperimentConfig, resolved: dict[str, Any] | None = None) -> str:
    """Points with equal structure very likely share one compiled batch (workers regroup exactly);
    ``resolved``: :func:`~poledrone.config.loader.resolved_dict` of ``config``, if at hand."""
    controller, *rest = _structure_parts(config, resolved_dict(config) if resolved is None else resolved)
    return json.dumps([_shape(controller), *rest], sort_keys=True)


def same_as_last(label, parts):
    """``label(config, resolved)``, reused while ``parts(config, resolved)`` equals the last point's:
    consecutive points of a sweep mostly share their structure and design (one plan's memory)."""
    last: list = [None, None]

    def labelled(config: ExperimentConfig, resolved: dict[str, Any]):
        key = parts(config, resolved)
        if last[1] is None or key != last[0]:
            last[0], last[1] = key, label(config, resolved)
        return last[1]

    return labelled


def _design_once(config: ExperimentConfig, *, plants: dict):
    """:func:`~poledrone.sweep.batch.design_point` of ``config``, or None if it fails (the workers
    then design it, and their rows say why)."""
    try:
        return design_point(config, plants=plants)
    except Exception:
        return None


class Batches:
    """A sweep's batches, built one at a time as they are iterated (``len`` is known up front).

    Points are grouped by their plan group (the structure :func:`_structure` labels) in order of
    first appearance, and each group is cut into batches of ``size`` points, in plan order.  A
    design that the points of two or more batches fly is computed when the first of those batches
    is built, sent with each of them, and dropped after the last one; a design whose points all
    fall in one batch is left to its worker, and so is one that fails here (its rows then say why).
    At most :data:`MAX_SHARED` designs are held at a time (a grid whose outer axis is the flown
    plant would otherwise hold every design until its second batch); past that, the workers design
    them, with the same result.
    """

    def __init__(self, points, groups: list[list[int]], sizes: list[int], *, traces_dir: str, save_traces: str,
                 margins: bool):
        self.points, self.groups, self.sizes = points, groups, sizes
        self.traces_dir, self.save_traces, self.margins = traces_dir, save_traces, margins
        self.batches_of: dict[int, int] = {}  # design index -> batches whose points fly it
        for chunk in self._chunks():
            for d in set(points.designs[k] for k in chunk):
                self.batches_of[d] = self.batches_of.get(d, 0) + 1

    def _chunks(self):
        for members, size in zip(self.groups, self.sizes):
            for i in range(0, len(members), size):
                yield members[i:i + size]

    def __len__(self) -> int:
        return sum(math.ceil(len(members) / size) for members, size in zip(self.groups, self.sizes))

    def __iter__(self):
        points = self.points
        left = dict(self.batches_of)  # design index -> batches still to build that fly it
        shared: dict[int, Any] = {}  # design index -> its Design (None: it failed here), while needed
        plants: dict = {}  # the shared designs' plant analyses (cleared past MAX_SHARED)
        for chunk in self._chunks():
            designs = []
            for d in dict.fromkeys(points.designs[k] for k in chunk):
                if d in shared or (left[d] > 1 and len(shared) < MAX_SHARED):  # a later batch flies it too
                    if d not in shared:
                        if len(plants) >= MAX_SHARED:
                            plants.clear()
                        shared[d] = _design_once(points.config(next(k for k in chunk if points.designs[k] == d)),
                                                 plants=plants)
                    if shared[d] is not None:
                        designs.append((points.design_keys[d], shared[d]))
                left[d] -= 1
                if left[d] == 0:
                    shared.pop(d, None)
            tasks = tuple(Task(id=points.ids[k], values=points.values[k], config=points.data(k),
                               design=points.design_keys[points.designs[k]]) for k in chunk)
            yield Batch(tasks=tasks, traces_dir=self.traces_dir, save_traces=self.save_traces,
                        margins=self.margins, designs=tuple(designs))


def make_batches(points, *, workers: int, batch_size: int | None, traces_dir: Path,
                 save_traces: str, margins: bool = False, skip: frozenset[str] = frozenset()) -> Batches:
    """Group the points not in ``skip`` by structure and cut each group into batches (built lazily).

    Parameters
    ----------
    points : a plan's :class:`~poledrone.sweep.points.PointSet` (ids, values, groups, designs, ``data(i)``)
    workers : the workers the batches are sized for (about 4 batches per worker and group, at most
        :data:`MAX_BATCH` points each, :data:`MAX_BATCH_UNTRACED` when no traces are kept), unless
        ``batch_size`` is given
    skip : ids already done
    """
    groups: dict[int, list[int]] = {}
    for k, (pid, group) in enumerate(zip(points.ids, points.groups)):
        if pid not in skip:
            groups.setdefault(group, []).append(k)
    members = list(groups.values())
    cap = MAX_BATCH_UNTRACED if save_traces == "none" else MAX_BATCH
    sizes = [batch_size or max(1, min(cap, math.ceil(len(m) / (4 * workers)))) for m in members]
    return Batches(points, members, sizes, traces_dir=str(traces_dir), save_traces=save_traces, margins=margins)
