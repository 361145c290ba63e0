"""A sweep's memory stays bounded: the plan keeps no config per point, batches are built and
submitted as a bounded stream, rows are read back from the table one at a time.  (The peak
RSS itself is measured by benchmarks/bench_memory.py, not here.)"""

from __future__ import annotations

import copy
import gc
import types
from concurrent.futures import Future
from pathlib import Path

import pytest

from conftest import short
from poledrone.config.loader import Override, apply_override, format_value, resolved_dict, validate
from poledrone.config.schema import ExperimentConfig
from poledrone.results.table import iter_rows, read_header, read_rows
from poledrone.sweep import runners
from poledrone.sweep.batch import Batch
from poledrone.sweep.batching import make_batches
from poledrone.sweep.engine import SweepOptions, TableRows, plan_sweep, run_sweep
from poledrone.sweep.points import PointSet, point_data
from poledrone.sweep.summary import summarize

MASSES = "plant.mass=linspace(0.4, 0.6, 40)"


def reachable(root, kind: type) -> int:
    """Instances of ``kind`` reachable from ``root`` (not through classes, modules or functions)."""
    seen, stack, found = set(), [root], 0
    while stack:
        obj = stack.pop()
        if id(obj) in seen or isinstance(obj, (type, types.ModuleType, types.FunctionType)):
            continue
        seen.add(id(obj))
        found += isinstance(obj, kind)
        stack.extend(gc.get_referents(obj))
    return found


def test_the_plan_keeps_no_config_per_point():
    plan = plan_sweep(short(duration=0.2), grid=[MASSES, "noise.seed=1,2"])
    assert len(plan.points) == 80
    assert reachable(plan, ExperimentConfig) == 1  # the base config; a config per point would make it 81
    assert reachable(plan.points, ExperimentConfig) == 0
    # each point's config is rebuilt on demand, the one the plan validated (same id, same values)
    from poledrone.sweep.grid import config_id
    for p in (plan.points[0], plan.points[37], plan.points[-1]):
        assert config_id(p.config) == p.id and p.config.plant.mass == dict(p.values)["plant.mass"]
    assert [p.id for p in plan.points] == list(plan.points.ids) and len(set(plan.points.ids)) == 80
    assert [p.id for p in plan.points[2:5]] == list(plan.points.ids[2:5])
    with pytest.raises(IndexError):
        plan.points[80]


@pytest.mark.parametrize("overrides", [
    [("plant.mass", 0.7)],
    [("design_plant.mass", 0.45), ("design_plant.pole_length", 0.9)],  # no design plant in the base: a copy of plant
    [("reference.kind", "setpoint")],  # another kind starts from its own defaults
    [("reference.kind", "circle"), ("reference.radius", 0.3)],  # the same kind keeps its values
    [("observer.poles", [-1, -2, -5, -12])],
    [("noise.signals.x.std", 0.01)],  # a mapping created on the way
])
def test_point_data_is_the_loaders_override_and_leaves_the_base_alone(overrides):
    base = resolved_dict(short({"observer": {"poles": [-10, -20, -50, -120]}}, duration=0.2))
    pristine = copy.deepcopy(base)
    ovs = tuple(Override(path=tuple(k.split(".")), value=v, text=f"{k}={format_value(v)}") for k, v in overrides)
    want = copy.deepcopy(base)
    for ov in ovs:  # what build_points did: the loader's apply_override on a deep copy
        if ov.path[0] == "design_plant" and "design_plant" not in want:
            want["design_plant"] = copy.deepcopy(want["plant"])
        want = apply_override(want, ov)
    got = point_data(base, ovs)
    assert got == want and base == pristine
    assert validate(got, source="x") == validate(want, source="x")
    assert base == pristine  # validating a point (in the planner or a worker) leaves the shared base alone


def test_batches_are_built_as_they_are_taken(monkeypatch):
    plan = plan_sweep(short(duration=0.2), grid=[MASSES])
    calls = []
    data = PointSet.data
    monkeypatch.setattr(PointSet, "data", lambda self, i: calls.append(i) or data(self, i))
    skip = frozenset(plan.points.ids[:5])
    batches = make_batches(plan.points, workers=2, batch_size=4, traces_dir=Path("/tmp"), save_traces="none",
                           skip=skip)
    assert len(batches) == 9 and calls == []  # 35 points in batches of 4, none built yet
    first = next(iter(batches))
    assert [t.id for t in first.tasks] == list(plan.points.ids[5:9]) and calls == [5, 6, 7, 8]
    tasks = [t for b in batches for t in b.tasks]
    assert [t.id for t in tasks] == list(plan.points.ids[5:])
    assert validate(tasks[3].config, source="x") == plan.points[8].config


class FakeExecutor:
    """Runs nothing: each submitted batch's future is already done."""

    def __init__(self):
        self.submitted = 0

    def submit(self, fn, batch):
        self.submitted += 1
        future = Future()
        future.set_result([batch.tasks[0].id])
        return future


def test_the_local_pool_keeps_a_bounded_number_of_batches_in_flight():
    pool = runners.LocalPool(2)
    pool.executor = FakeExecutor()
    taken = []

    def batches():
        for i in range(50):
            taken.append(i)
            yield Batch(tasks=(types.SimpleNamespace(id=str(i)),), traces_dir="/tmp", save_traces="none")

    reported, most = [], []

    def on_rows(rows):
        reported.extend(rows)
        most.append(len(taken) - len(reported))  # taken from the iterable, not yet reported

    pool.run(batches(), on_rows)
    assert reported == [str(i) for i in range(50)] and pool.executor.submitted == 50
    assert max(most) < runners.IN_FLIGHT * 2


def write_table(path: Path, lines: list[str]) -> Path:
    path.write_text("".join(lines), encoding="utf-8")
    return path


def test_table_rows_are_the_latest_row_per_point_read_on_demand(tmp_path):
    table = write_table(tmp_path / "metrics.csv", [
        "id,m,status,error\n", "a,1.0,completed,\n", "b,2.0,completed,\n", "x,9.0,completed,\n",
        "a,3.0,pole_dropped,\"why, with a comma\"\n", "c,4.0,completed,\n", "c,5.0,comp"])  # cut off by a kill
    header, rows = read_rows(table)
    assert read_header(table) == header == ("id", "m", "status", "error") and list(iter_rows(table)) == rows
    want = list({r["id"]: r for r in rows if r["id"] in {"a", "b", "c"}}.values())  # what the outcome held before
    got = TableRows(table, frozenset({"a", "b", "c"}))
    assert list(got) == want and len(got) == 3 and got[0]["m"] == "3.0" and got[-1]["m"] == "4.0"
    assert got[1:] == want[1:]
    with open(table, "a", encoding="utf-8") as f:  # appended later (another sweep): not this outcome's
        f.write("leted,\nb,7.0,completed,\n")
    assert list(got) == want
    assert [r["m"] for r in TableRows(table, frozenset({"b", "c"}))] == ["7.0", "5.0"]
    s = summarize(got, metrics=("m",))
    assert (s.total, s.completed) == (3, 2) and s.quantities[1].estimate == pytest.approx(3.0)


def test_a_sweep_and_its_resume_from_the_streamed_plan(tmp_path):
    config = short(duration=0.2)
    grid = ("plant.mass=uniform(0.45, 0.55, 6)",)
    first = run_sweep(config, options=SweepOptions(out=tmp_path, grid=grid, workers=1, batch_size=4),
                      reporter=None)
    assert first.ran == 6 and [r["id"] for r in first.rows] == list(first.plan.points.ids)
    again = run_sweep(config, options=SweepOptions(out=tmp_path, grid=grid, workers=1), reporter=None)
    assert (again.ran, again.skipped, len(again.rows)) == (0, 6, 6)
    assert list(again.rows) == list(first.rows) and first.summary == again.summary
