"""The options of a sweep, checked once: :class:`SweepOptions`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..config.loader import ConfigError

TRACE_MODES = ("none", "failed", "all")
DEFAULT_RANK = "rms_position_error_m"


@dataclass(frozen=True)
class SweepOptions:
    """How to run a sweep (everything but the base config and the progress reporter).

    Attributes
    ----------
    grid : ``PATH=VALUES`` strings; they win over the config's ``sweep`` section on the same path
    zip : pair the grid's values instead of their Cartesian product
    out : output folder (default ``results/sweeps/<name>/``)
    workers : local processes (default: all cores; 1 runs in this process); with
        ``scheduler`` only the batch size follows it (default: the cluster's threads)
    resume : require an existing table in ``out`` (running again resumes anyway)
    save_traces : 'none', 'failed' (status other than completed) or 'all' HDF5 files
    rank_by : metric for the summary's ranking (checked against the plan before running)
    scheduler : ``tcp://host:port`` of a Dask scheduler; replaces the local pool
    batch_size : points per worker call (default: up to 32, about 4 calls per worker)
    seed : seed of the random axes (default: the config's ``sweep.seed``)
    margins : add each design's delay and motor-lag margins (s) to its row

    Raises
    ------
    ConfigError : on construction, an option out of range (one line each)
    """

    grid: tuple[str, ...] = ()
    zip: bool = False
    out: Path | None = None
    workers: int | None = None
    resume: bool = False
    save_traces: str = "failed"
    rank_by: str = DEFAULT_RANK
    scheduler: str | None = None
    batch_size: int | None = field(default=None)
    seed: int | None = None
    margins: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "grid", tuple(self.grid))
        if self.out is not None:
            object.__setattr__(self, "out", Path(self.out))
        problems = []
        if self.save_traces not in TRACE_MODES:
            problems.append(f"--save-traces must be one of {', '.join(TRACE_MODES)} (got {self.save_traces!r})")
        if self.workers is not None and self.workers < 1:
            problems.append(f"--workers must be >= 1 (got {self.workers})")
        if self.seed is not None and self.seed < 0:
            problems.append(f"--seed must be >= 0 (got {self.seed})")
        if self.batch_size is not None and self.batch_size < 1:
            problems.append(f"--batch-size must be >= 1 (got {self.batch_size})")
        if problems:
            raise ConfigError(problems)


class SweepError(ConfigError):
    """A sweep that cannot start (bad or busy output folder, unreachable scheduler): exit 2."""
