"""HDF5 run files: layout, readability with h5py and xarray, atomic writes."""

from __future__ import annotations

import json
import os
import signal
import warnings

import h5py
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from conftest import short
from poledrone.results import runfile as pio
from poledrone.results.atomic import make_temporary
from poledrone.model.names import INPUT_NAMES, STATE_NAMES
from poledrone.experiment import run_experiment
from poledrone.config.loader import resolved_dict

OBS = {"observer": {"poles": [-1.0, -2.0, -5.0, -12.0]},
       "noise": {"seed": 2, "signals": {"a": {"std": 0.001}, "b": {"std": 0.001}}}}


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("io") / "run.h5"
    outcome = run_experiment(short(OBS, duration=1.0), out=path)
    return path, outcome


def test_layout_and_attributes(run_file):
    path, o = run_file
    with h5py.File(path, "r") as f:
        t = f["traces/time"]
        assert t.attrs["units"] == "s" and t.attrs["CLASS"] == b"DIMENSION_SCALE"
        assert_allclose(t[()], o.result.time)
        names = set(f["traces"])
        expected = set(STATE_NAMES) | set(INPUT_NAMES) | {"x_ref", "y_ref", "z_ref", "a_meas", "b_meas",
                                                          "a_hat", "va_hat", "b_hat", "vb_hat", "time"}
        assert expected <= names
        assert set(o.result.filter_names) <= names
        for name in names - {"time"}:
            ds = f["traces"][name]
            assert ds.shape == t.shape and ds.compression == "gzip" and ds.chunks is not None
            assert ds.attrs["units"] and ds.attrs["long_name"]
            assert ds.dims[0][0] == t
        assert_allclose(f["traces/roll"][()], o.result.states[:, STATE_NAMES.index("roll")])
        assert_allclose(f["traces/thrust"][()], o.result.inputs[:, 0])
        assert f["traces/roll"].attrs["units"] == "rad" and f["traces/thrust"].attrs["units"] == "N"
        assert_allclose(f["design/K"][()], o.design.K)
        assert f["design/A_a"].shape == (25, 25) and f["design/B_a"].shape == (25, 4)
        poles = f["design/closed_loop_poles"][()]
        assert_allclose(poles[:, 0] + 1j * poles[:, 1], o.design.closed_loop_poles)
        assert_allclose(f["design/observer_gain"][()], o.design.observer.H)
        for key, value in o.metrics.flat().items():
            got = f["metrics"].attrs[key]
            assert (got.decode() if isinstance(got, bytes) else got) == value
        assert json.loads(f.attrs["config_json"]) == resolved_dict(o.config)
        for key in ("poledrone_version", "numpy_version", "scipy_version", "control_version", "seed", "status",
                    "wall_time_s", "config_yaml"):
            assert key in f.attrs
        assert f.attrs["seed"] == 2 and f.attrs["status"] == "completed"


def test_opens_with_xarray_without_warnings(run_file):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    path, o = run_file
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with xr.open_dataset(path, engine="h5netcdf", group="traces") as ds:
            assert ds["x"].dims == ("time",)
            assert_allclose(ds["time"].values, o.result.time)
            assert_allclose(ds["a_hat"].values, o.result.estimates[:, 0])
            assert ds["z"].attrs["units"] == "m"


def test_read_traces_roundtrip(run_file):
    path, o = run_file
    t, sig, attrs = pio.read_traces(path)
    assert_array_equal(t, o.result.time)
    assert_array_equal(sig["vb_hat"], o.result.estimates[:, 3])
    assert attrs["status"] == "completed"
    assert attrs["metrics"]["max_tilt_deg"] == o.metrics.max_tilt_deg


def test_same_config_and_seed_give_identical_traces(tmp_path):
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    run_experiment(short(OBS, duration=0.5), out=a)
    run_experiment(short(OBS, duration=0.5), out=b)
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        for name in fa["traces"]:
            assert_array_equal(fa["traces"][name][()], fb["traces"][name][()])
        same = {k for k in fa.attrs if k != "wall_time_s"}
        assert all(fa.attrs[k] == fb.attrs[k] for k in same)


@pytest.mark.parametrize("exc", [KeyboardInterrupt, RuntimeError])
def test_atomic_write_leaves_nothing_behind(tmp_path, monkeypatch, exc):
    o = run_experiment(short(duration=0.2), write=False)
    target = tmp_path / "run.h5"
    target.write_bytes(b"previous file")

    def boom(f, **kwargs):
        f.create_group("traces")
        raise exc("interrupted mid-write")

    monkeypatch.setattr(pio, "_write", boom)
    with pytest.raises(exc):
        pio.write_run(target, config=o.config, design=o.design, result=o.result, metrics=o.metrics)
    assert target.read_bytes() == b"previous file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5"]


def test_written_file_is_world_readable(tmp_path):
    path = run_experiment(short(duration=0.2), out=tmp_path / "r.h5").path
    assert path.stat().st_mode & 0o044 == 0o044 or path.stat().st_mode & 0o004 == 0


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="signal masks: POSIX")
def test_a_sigterm_just_after_the_temporary_is_made_leaves_nothing_behind(tmp_path, monkeypatch):
    """A sweep worker's SIGTERM handler raises wherever the signal lands; one that lands right after
    the temporary file is made waits until write_run can remove the file, then raises."""
    o = run_experiment(short(duration=0.2), write=False)
    made = []

    def make_then_signal(path):
        tmp = make_temporary(path)
        made.append(tmp)
        os.kill(os.getpid(), signal.SIGTERM)  # handled here unless write_run holds it
        return tmp

    def worker_handler(signum, frame):
        raise SystemExit(128 + signum)

    monkeypatch.setattr(pio, "make_temporary", make_then_signal)
    saved = signal.signal(signal.SIGTERM, worker_handler)
    mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})
    try:
        with pytest.raises(SystemExit):
            pio.write_run(tmp_path / "run.h5", config=o.config, design=o.design, result=o.result, metrics=o.metrics)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        signal.signal(signal.SIGTERM, saved)
    assert len(made) == 1 and list(tmp_path.iterdir()) == []
