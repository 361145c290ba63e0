"""One experiment end to end: config -> design -> simulation -> metrics -> HDF5 file."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .config.schema import ExperimentConfig
from .control.design import Design, design
from .results.runfile import write_run
from .results.metrics import Metrics, compute_metrics
from .sim.simulate import SimResult, simulate

RUNS_DIR = Path("results/runs")


@dataclass(frozen=True)
class RunOutcome:
    """What ``poledrone run`` produced."""

    config: ExperimentConfig
    design: Design
    result: SimResult
    metrics: Metrics
    path: Path | None


def default_run_path(config: ExperimentConfig) -> Path:
    """``results/runs/<name>.h5`` relative to the working directory."""
    return RUNS_DIR / f"{config.name}.h5"


def run_experiment(config: ExperimentConfig, *, out: str | Path | None = None, write: bool = True) -> RunOutcome:
    """Design, simulate, measure and (by default) write one run.

    Parameters
    ----------
    config : validated experiment
    out : HDF5 path (default :func:`default_run_path`)
    write : write the HDF5 file

    Raises
    ------
    DesignError : the controller or observer cannot be designed
    """
    d = design(config)
    result = simulate(config, d)
    metrics = compute_metrics(result, config=config)
    path = None
    if write:
        path = write_run(Path(out) if out is not None else default_run_path(config), config=config, design=d, result=result, metrics=metrics)
    return RunOutcome(config=config, design=d, result=result, metrics=metrics, path=path)
