"""What the figures read from one HDF5 run file (:mod:`poledrone.results.runfile` layout).

:func:`read_run` reads the time-first traces, their units and the run's status, and validates
the run's resolved config (its ``config_json`` attribute) again, so the figures take the window,
the pole length and the kinds from the config model; a file that is not a run file is a
:class:`~.figures.PlotError`.  h5py is imported only when a file is read.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from ..config.schema import ExperimentConfig
from .figures import PlotError


@dataclass(frozen=True)
class RunData:
    """What the figures need from one run file.

    ``config`` is the run's resolved config (its ``config_json`` attribute, validated again by
    :class:`ExperimentConfig`), so the window, the pole length and the kinds come from the
    config model and its defaults, never from a second copy of them here.
    """

    path: Path
    time: np.ndarray
    signals: dict
    units: dict
    config: ExperimentConfig
    status: str
    message: str
    end_time: float

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def duration(self) -> float:
        """s, the configured duration (a run that stopped early ends before it)."""
        return self.config.simulation.duration

    @property
    def window_start(self) -> float:
        """s, start of the metrics evaluation window (``simulation.window_start``)."""
        return self.config.simulation.window_start

    @property
    def pole_length(self) -> float:
        """m, the flown plant's pole length."""
        return self.config.plant.pole_length

    @property
    def reference_kind(self) -> str:
        return self.config.reference.kind

    @property
    def controller_kind(self) -> str:
        return self.config.controller.kind

    @property
    def stopped(self) -> bool:
        return self.status != "completed"

    @property
    def has_observer(self) -> bool:
        return all(f"{s}_hat" in self.signals for s in ("a", "va", "b", "vb"))

    def observer_label(self) -> str:
        poles = self.config.observer.pole_values() if self.config.observer is not None else ()
        shown = [f"{p.real:g}" if p.imag == 0 else f"{p.real:g}{p.imag:+g}j" for p in poles]
        return f"observer {{{', '.join(shown)}}}" if shown else "observer"


def read_run(path: str | Path) -> RunData:
    """Read a run file for plotting; :class:`PlotError` if it is not one."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise PlotError(f"{path}: no such run file")
    try:
        with h5py.File(path, "r") as f:
            g = f["traces"]
            time = g["time"][()]
            signals = {k: g[k][()] for k in g if k != "time"}
            units = {k: _text(g[k].attrs.get("units", "")) for k in g}
            attrs = {k: _text(v) for k, v in f.attrs.items()}
    except (OSError, KeyError) as exc:
        raise PlotError(f"{path}: not a poledrone run file ({' '.join(str(exc).split())})") from None
    if "config_json" not in attrs:
        raise PlotError(f"{path}: not a poledrone run file (no config_json attribute)")
    try:
        config = ExperimentConfig.model_validate_json(attrs["config_json"])
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(k) for k in first["loc"]) or "config"
        raise PlotError(f"{path}: the run's config_json does not validate ({where}: {first['msg']})") from None
    return RunData(
        path=path, time=time, signals=signals, units=units, config=config,
        status=str(attrs.get("status", "completed")), message=str(attrs.get("message", "")),
        end_time=float(attrs.get("end_time_s", time[-1] if time.size else 0.0)),
    )


def _text(value):
    return value.decode() if isinstance(value, bytes) else value
