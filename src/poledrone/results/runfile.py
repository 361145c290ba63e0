"""HDF5 run files: traces, design matrices, metrics and provenance, written atomically.

Layout (netCDF4-compatible, so xarray opens it with ``engine="h5netcdf"``)::

    /traces/time                 (N,) s, dimension scale
    /traces/<signal>             (N,) one per signal, shuffle + gzip 1, chunked along time,
                                 attrs units, long_name
    /design/A, B, K, A_a, B_a    matrices; closed_loop_poles, observer_* as (n, 2) [re, im]
    /metrics                     attrs: one per metric (nested ones dotted)
    /  (root attrs)              config_json, config_yaml, poledrone/numpy/scipy/control
                                 versions, seed, status, message, end_time_s, substeps,
                                 rk4_step_s, wall_time_s

A temporary file in the target folder is renamed into place only once complete, so a
crash or Ctrl-C leaves neither a half-written file nor a temporary one.  Ctrl-C or SIGTERM
while the file is written is held until h5py has closed it (a KeyboardInterrupt inside
h5py's cleanup would be swallowed), then raised: the temporary file is removed, nothing is
renamed.  Only a hard kill (SIGKILL, power cut) leaves a temporary file, named after its
process (:mod:`poledrone.results.atomic`); the next run writing into that folder removes it.
"""

from __future__ import annotations

import json
import signal
import threading
from contextlib import contextmanager
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import h5py
import numpy as np
import scipy
import yaml

from .. import __version__
from ..config.schema import ExperimentConfig
from ..control.design import Design
from ..config.checks import run_warnings
from ..config.loader import resolved_dict
from .atomic import check_file_path, finish, make_temporary, remove_dead_temporaries
from .metrics import Metrics
from ..model.names import INPUT_LONG_NAMES, INPUT_NAMES, INPUT_UNITS, STATE_LONG_NAMES, STATE_NAMES, STATE_UNITS
from ..sim.simulate import ESTIMATE_NAMES, SimResult

CHUNK = 4096
# byte shuffle + fast gzip: 3.5 MB for the 15-s circle (5.2 MB raw), written in half the
# time of plain gzip at its default level 4 (4.2 MB)
COMPRESSION = {"compression": "gzip", "compression_opts": 1, "shuffle": True}


def _dist_version(name: str) -> str:
    """An installed distribution's version without importing it (python-control takes seconds)."""
    try:
        return version(name)
    except PackageNotFoundError:
        return "not installed"


def _signals(result: SimResult) -> list[tuple[str, np.ndarray, str, str]]:
    """(name, values (N,), units, long_name) for every trace."""
    out = [(s, result.states[:, i], STATE_UNITS[i], STATE_LONG_NAMES[i]) for i, s in enumerate(STATE_NAMES)]
    out += [(u, result.inputs[:, i], INPUT_UNITS[i], INPUT_LONG_NAMES[i]) for i, u in enumerate(INPUT_NAMES)]
    out += [(f"du_{u}", result.du[:, i], INPUT_UNITS[i], f"{INPUT_LONG_NAMES[i]}, deviation from hover")
            for i, u in enumerate(INPUT_NAMES)]
    out += [(f"{p}_ref", result.reference[:, i], "m", f"{p} position reference") for i, p in enumerate("xyz")]
    measured = ("a", "b") + tuple(s for s in result.noisy_channels if s not in ("a", "b"))
    for s in measured:
        i = STATE_NAMES.index(s)
        out.append((f"{s}_meas", result.measurements[:, i], STATE_UNITS[i], f"measured {STATE_LONG_NAMES[i]}"))
    if result.estimates is not None:
        units = ("m", "m/s", "m", "m/s")
        for k, name in enumerate(ESTIMATE_NAMES):
            out.append((name, result.estimates[:, k], units[k], f"observer estimate of {name[:-4]}"))
    for k, name in enumerate(result.filter_names):
        out.append((name, result.filter_states[:, k], "1", f"controller filter state {name}"))
    rotors = result.rotor_thrust is not None
    if result.sampled or result.delayed or rotors:
        held = ", held between samples" if result.sampled else ""
        out += [(f"cmd_{u}", result.command[:, i], INPUT_UNITS[i], f"controller command: {INPUT_LONG_NAMES[i]}{held}")
                for i, u in enumerate(INPUT_NAMES)]
    if result.delayed:
        out += [(f"delayed_cmd_{u}", result.delayed_command[:, i], INPUT_UNITS[i],
                 f"command after the latency: {INPUT_LONG_NAMES[i]}") for i, u in enumerate(INPUT_NAMES)]
    if rotors:
        out += [(f"rotor_thrust_{k + 1}", result.rotor_thrust[:, k], "N", f"thrust delivered by rotor {k + 1}")
                for k in range(result.rotor_thrust.shape[1])]
        out += [(f"rotor_command_{k + 1}", result.rotor_command[:, k], "N",
                 f"thrust the mixer asks of rotor {k + 1}, before saturation") for k in range(result.rotor_command.shape[1])]
    if result.disturbed:
        out += [(f"wind_f{a}", result.disturbance_force[:, k], "N", f"disturbance force on the drone along {a} (wind + gusts)")
                for k, a in enumerate("xyz")]
    return out


def _poles(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, complex)
    return np.column_stack([values.real, values.imag]) if values.size else np.zeros((0, 2))


def _write(f: h5py.File, *, config: ExperimentConfig, design: Design, result: SimResult, metrics: Metrics) -> None:
    resolved = resolved_dict(config)
    f.attrs["config_json"] = json.dumps(resolved, sort_keys=True)
    f.attrs["config_yaml"] = yaml.safe_dump(resolved, sort_keys=False)
    f.attrs["poledrone_version"] = __version__
    f.attrs["numpy_version"] = np.__version__
    f.attrs["scipy_version"] = scipy.__version__
    f.attrs["control_version"] = _dist_version("control")
    f.attrs["seed"] = config.noise.seed
    f.attrs["status"] = result.status
    f.attrs["message"] = result.message
    f.attrs["end_time_s"] = result.end_time
    f.attrs["substeps"] = result.substeps
    f.attrs["rk4_step_s"] = result.step
    f.attrs["fastest_mode_rad_s"] = result.fastest_mode
    f.attrs["wall_time_s"] = result.wall_time
    f.attrs["warnings"] = json.dumps(list(run_warnings(config)))
    traces = f.create_group("traces")
    n = result.time.size
    chunks = (max(1, min(n, CHUNK)),)
    time = traces.create_dataset("time", data=result.time, chunks=chunks, **COMPRESSION)
    time.attrs["units"] = "s"
    time.attrs["long_name"] = "time"
    time.make_scale("time")
    for name, values, units, long_name in _signals(result):
        ds = traces.create_dataset(name, data=np.asarray(values, float), chunks=chunks, **COMPRESSION)
        ds.attrs["units"] = units
        ds.attrs["long_name"] = long_name
        ds.dims[0].attach_scale(time)
    g = f.create_group("design")
    g.attrs["kind"] = design.kind
    g.attrs["augmented_states"] = json.dumps(list(design.augmented_states))
    for key in ("A", "B"):
        g.create_dataset(key, data=getattr(design.linear, key))
    for key in ("K", "A_a", "B_a", "Q_a", "R_a", "N_a"):
        g.create_dataset(key, data=getattr(design, key))
    g.create_dataset("closed_loop_poles", data=_poles(design.closed_loop_poles)).attrs["columns"] = "re, im"
    g.attrs["controllability_plant"] = json.dumps(design.controllability_plant.as_dict())
    g.attrs["controllability_augmented"] = json.dumps(design.controllability_augmented.as_dict())
    if design.observer is not None:
        obs = design.observer
        g.create_dataset("observer_gain", data=obs.H)
        g.create_dataset("observer_poles_requested", data=_poles(obs.requested_poles)).attrs["columns"] = "re, im"
        g.create_dataset("observer_poles", data=_poles(obs.achieved_poles)).attrs["columns"] = "re, im"
        g.attrs["observability"] = json.dumps(obs.observability.as_dict())
    m = f.create_group("metrics")
    for key, value in metrics.flat().items():
        m.attrs[key] = value


@contextmanager
def _recording(handlers: dict):
    """Inside the block the signals of ``handlers`` (signal -> its handler, put back as the block
    ends) only record that they came, in order; yields that list.  Main thread only."""
    came: list[int] = []
    for s in handlers:
        signal.signal(s, lambda signum, frame: came.append(signum))
    try:
        yield came
    finally:
        for s, handler in handlers.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)


@contextmanager
def _signals_held():
    """Hold SIGINT and SIGTERM inside the block; yields the list of the signals that came.

    Only where Ctrl-C raises in Python (the main thread of a command); a sweep's pool
    worker, which ignores Ctrl-C (its parent handles it) and unwinds on SIGTERM, keeps its
    own handlers.  A held signal is passed on to the handler it was held from when the
    block ends (which raises KeyboardInterrupt, and records it for the command).
    """
    if (threading.current_thread() is not threading.main_thread()
            or not callable(signal.getsignal(signal.SIGINT))):
        yield []
        return
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with _recording(saved) as came:
        yield came
    for signum in came[:1]:
        handler = saved.get(signum)
        if callable(handler):
            handler(signum, None)  # e.g. the command's handler: records the interrupt and raises
        raise KeyboardInterrupt


def write_run(path: str | Path, *, config: ExperimentConfig, design: Design, result: SimResult, metrics: Metrics,
              clean: bool = True) -> Path:
    """Write one run's HDF5 file atomically; returns the final path.

    Parameters
    ----------
    clean : first remove the dead temporary files of the target folder
        (:func:`~poledrone.results.atomic.remove_dead_temporaries`)

    Raises
    ------
    IsADirectoryError : ``path`` is a folder
    ValueError : ``result`` kept no traces (integrated without logs: nothing to write)
    KeyboardInterrupt : Ctrl-C or SIGTERM came while writing (no file written, no temporary left)
    """
    if not result.has_traces:
        raise ValueError("the run was integrated without traces (a sweep with save_traces: none): no run file to write")
    path = Path(path)
    check_file_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if clean:
        remove_dead_temporaries(path.parent)
    tmp = None
    try:
        # a pool worker's SIGTERM handler raises wherever the signal lands: between mkstemp and this
        # try it left the file behind; a signal that comes while the temporary is made is handled
        # once its name is known here
        with _deferred():
            tmp = make_temporary(path)
        with _signals_held():  # a signal that came is raised (KeyboardInterrupt) as the block ends
            with h5py.File(tmp, "w", track_order=True) as f:
                _write(f, config=config, design=design, result=result, metrics=metrics)
        finish(tmp, path)
    except BaseException:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise
    return path


@contextmanager
def _deferred():
    """Inside the block, SIGINT and SIGTERM only record that they came (where they have Python
    handlers, in the main thread); as it ends, the handler of the first that came runs (a pool
    worker's SIGTERM handler raises SystemExit, a command's SIGINT handler KeyboardInterrupt)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = {s: h for s in (signal.SIGINT, signal.SIGTERM) if callable(h := signal.getsignal(s))}
    with _recording(saved) as came:
        yield
    for signum in came[:1]:
        saved[signum](signum, None)


def read_traces(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray], dict]:
    """Read a run file back: time (N,), {signal: (N,)}, and the root attributes."""
    with h5py.File(path, "r") as f:
        g = f["traces"]
        time = g["time"][()]
        signals = {k: g[k][()] for k in g if k != "time"}
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
        attrs["metrics"] = dict(f["metrics"].attrs) if "metrics" in f else {}
    return time, signals, attrs
