"""Figures: every topic headless for each kind of run, data on the axes equal to the file's."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from poledrone.cli import app
from poledrone.experiment import run_experiment
from poledrone.results.runfile import read_traces
from poledrone.config.loader import config_from_dict
from poledrone.plot.figures import PlotError, save_figure
from poledrone.plot.run import plot_run, run_figures
from poledrone.plot.observer import observer_comparison_figure, plot_observer_comparison
from poledrone.plot.sweep import sweep_figures
from poledrone.plot.weights import weight_figures

SLOW = [-1.0, -2.0, -5.0, -12.0]
FAST = [-10.0, -20.0, -50.0, -120.0]
SCENARIOS = {
    "setpoint": {"reference": {"kind": "setpoint"}},
    "circle": {"reference": {"kind": "circle"}},
    "lqr": {"reference": {"kind": "circle"}, "controller": {"kind": "lqr"}},
    "observer": {"reference": {"kind": "setpoint"},
                 "observer": {"poles": SLOW, "initial_estimate": {"a": 0.05, "b": -0.05}}},
    "observer_fast": {"reference": {"kind": "setpoint"},
                      "observer": {"poles": FAST, "initial_estimate": {"a": 0.05, "b": -0.05}}},
    "stopped": {"reference": {"kind": "circle"}, "simulation": {"pole_limit_deg": 1.0}},
}
RUN_KINDS = ["setpoint", "circle", "lqr", "observer", "stopped"]
TOPICS = ["xy", "z_roll", "pitch_yaw", "pole", "topview", "inputs"]
UNIT = re.compile(r"\[[^\]]+\]")


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("runs")
    out = {}
    for kind, data in SCENARIOS.items():
        data = {"name": kind, **data, "simulation": {"duration": 2.0, **data.get("simulation", {})}}
        out[kind] = run_experiment(config_from_dict(data), out=root / f"{kind}.h5").path
    return out


def _by_gid(ax, gid):
    found = [line for line in ax.lines if line.get_gid() == gid]
    assert len(found) == 1, f"{gid}: {[line.get_gid() for line in ax.lines]}"
    return found[0]


def _axis_with(fig, gid):
    axes = [ax for ax in fig.axes if any(line.get_gid() == gid for line in ax.lines)]
    assert len(axes) == 1, gid
    return axes[0]


def _span(patch) -> tuple[float, float]:
    if hasattr(patch, "get_width"):
        return patch.get_x(), patch.get_x() + patch.get_width()
    xs = np.asarray(patch.get_xy())[:, 0]
    return xs.min(), xs.max()


def _same(line, x, y):
    np.testing.assert_allclose(line.get_xdata(), x, rtol=0, atol=0)
    np.testing.assert_allclose(line.get_ydata(), y, rtol=0, atol=0)


@pytest.mark.parametrize("kind", RUN_KINDS)
def test_run_figures_show_the_file_data(runs, kind):
    path = runs[kind]
    t, s, attrs = read_traces(path)
    figs = run_figures(path)
    assert list(figs) == TOPICS + (["observer"] if kind == "observer" else [])
    deg = np.degrees
    checks = {
        "xy": {"x": s["x"], "x_ref": s["x_ref"], "y": s["y"], "y_ref": s["y_ref"]},
        "z_roll": {"z": s["z"], "z_ref": s["z_ref"], "roll": deg(s["roll"])},
        "pitch_yaw": {"pitch": deg(s["pitch"]), "yaw": deg(s["yaw"])},
        "pole": {"a": s["a"], "b": s["b"], "pole_tilt": deg(np.arcsin(np.hypot(s["a"], s["b"]) / 1.0)),
                 "pole_axis_b": deg(np.arcsin(s["b"] / 1.0))},
        "inputs": {"thrust": s["thrust"], "tau_x": s["tau_x"], "tau_y": s["tau_y"], "tau_z": s["tau_z"],
                   "hover_thrust": s["thrust"] - s["du_thrust"]},
    }
    if kind == "observer":
        checks["observer"] = {n: s[n] for n in ("a", "va", "b", "vb", "a_hat", "va_hat", "b_hat", "vb_hat")}
    for topic, signals in checks.items():
        for gid, y in signals.items():
            _same(_by_gid(_axis_with(figs[topic], gid), gid), t, y)
    top = figs["topview"].axes[0]
    _same(_by_gid(top, "path"), s["x"], s["y"])
    _same(_by_gid(top, "ref_path"), s["x_ref"], s["y_ref"])
    assert top.get_xlabel() == "x [m]" and top.get_ylabel() == "y [m]"

    duration = 2.0
    window = (2.0 * duration / 3.0, duration)
    stopped = attrs["status"] != "completed"
    assert stopped == (kind == "stopped")
    for topic, fig in figs.items():
        for ax in fig.axes:
            assert UNIT.search(ax.get_xlabel()) and UNIT.search(ax.get_ylabel()), (topic, ax.get_ylabel())
            if topic == "topview":
                continue
            spans = [p for p in ax.patches if p.get_gid() == "window"]
            assert len(spans) == 1, topic
            np.testing.assert_allclose(_span(spans[0]), window)
            stops = [line for line in ax.lines if line.get_gid() == "early_stop"]
            assert len(stops) == int(stopped), topic
            if stopped:
                np.testing.assert_allclose(stops[0].get_xdata(), [attrs["end_time_s"]] * 2)
        if stopped:
            assert "pole dropped" in fig.get_suptitle()
    if stopped:
        assert attrs["end_time_s"] < duration
        _same(_by_gid(top, "early_stop"), s["x"][-1:], s["y"][-1:])


def test_plot_run_writes_one_file_per_topic_beside_the_run(runs):
    written = plot_run(runs["observer"])
    assert [p.name for p in written] == [f"observer_{t}.png" for t in TOPICS + ["observer"]]
    assert all(p.parent == runs["observer"].parent and p.stat().st_size > 1000 for p in written)
    with pytest.raises(PlotError, match="no such run file"):
        plot_run(runs["observer"].parent / "missing.h5")


@pytest.mark.parametrize("fmt", ["png", "svg", "pdf"])
def test_figures_are_byte_for_byte_deterministic(runs, tmp_path, fmt):
    one = save_figure(run_figures(runs["circle"], topics=["xy"])["xy"], tmp_path / f"a.{fmt}", fmt=fmt)
    two = save_figure(run_figures(runs["circle"], topics=["xy"])["xy"], tmp_path / f"b.{fmt}", fmt=fmt)
    assert one.read_bytes() == two.read_bytes()
    assert b"Date" not in one.read_bytes() or fmt == "pdf"


def test_weight_bode_diagrams_are_the_configured_filters():
    cfg = config_from_dict({"name": "fs", "controller": {"state_weights": {"vz": {"tf": {"num": [1, 2], "den": [1, 5]}}}}})
    fig = weight_figures(cfg)["weights"]
    mags = {ax.get_gid(): ax for ax in fig.axes if (ax.get_gid() or "").startswith("magnitude:")}
    phases = {ax.get_gid(): ax for ax in fig.axes if (ax.get_gid() or "").startswith("phase:")}
    assert set(mags) == {"magnitude:x+y", "magnitude:vx+vy", "magnitude:z", "magnitude:vz",
                         "magnitude:roll+pitch+yaw+a+va+b+vb", "magnitude:wx+wy+wz",
                         "magnitude:thrust+tau_x+tau_y+tau_z"}
    for key in ("x+y", "z", "vz", "thrust+tau_x+tau_y+tau_z"):
        assert UNIT.search(mags[f"magnitude:{key}"].get_ylabel())
        assert phases[f"phase:{key}"].get_xlabel() == "frequency ω [rad/s]"
    res = _by_gid(mags["magnitude:x+y"], "magnitude")
    w = res.get_xdata()
    np.testing.assert_allclose(res.get_ydata(), 20 * np.log10(500 / np.abs(9 - w**2)), rtol=1e-9)
    ph = _by_gid(phases["phase:x+y"], "phase").get_ydata()
    np.testing.assert_allclose(ph[w < 2.9], 0, atol=1e-4)
    np.testing.assert_allclose(ph[w > 3.1], -180, atol=1e-4)
    lead = mags["magnitude:thrust+tau_x+tau_y+tau_z"].lines[0]
    w = lead.get_xdata()
    np.testing.assert_allclose(lead.get_ydata(), 20 * np.log10(np.abs((0.03j * w + 1) / (0.0015j * w + 1))),
                               rtol=1e-9, atol=1e-12)
    tf = mags["magnitude:vz"].lines[0]
    w = tf.get_xdata()
    np.testing.assert_allclose(tf.get_ydata(), 20 * np.log10(np.abs((1j * w + 2) / (1j * w + 5))), atol=1e-9)
    integ = phases["phase:z"].lines[0]
    np.testing.assert_allclose(integ.get_ydata(), -90, atol=1e-4)
    assert "P_q1 = P_q3" in mags["magnitude:x+y"].get_title()


def test_plain_lqr_weights_are_drawn_as_constants():
    cfg = config_from_dict({"name": "lqr", "controller": {"kind": "lqr", "q": {"x": 123.0}}})
    fig = weight_figures(cfg)["weights"]
    assert "no frequency-shaped filters" in fig.get_suptitle()
    q = [p.get_height() for p in fig.axes[0].patches if p.get_gid() == "Q"]
    assert len(q) == 16 and q[0] == 123.0 and q[6] == cfg.controller.q["roll"]
    r = [p.get_height() for p in fig.axes[1].patches if p.get_gid() == "R"]
    assert r == [2.0] * 4


def _write_sweep(folder: Path) -> Path:
    folder.mkdir()
    gain, omega = "controller.state_weights.x.resonator.gain", "reference.omega"
    rows = [
        (0, 100, 2.0, 0.10, "completed", ""), (1, 300, 2.0, 0.05, "completed", ""),
        (2, 500, 2.0, 0.03, "completed", ""), (3, 100, 3.0, 0.20, "completed", ""),
        (4, 300, 3.0, 0.12, "pole_dropped", ""), (5, 500, 3.0, "", "design_failed", "not stabilizable"),
    ]
    with open(folder / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["id", gain, omega, "plant.mass", "rms_position_error_m", "observer_rms_error.va",
                    "status", "error"])
        for i, g, o, m, st, err in rows:
            w.writerow([i, g, o, 0.5, m, "", st, err])
    return folder


def test_sweep_line_chart_and_heatmap(tmp_path):
    folder = _write_sweep(tmp_path / "gains")
    gain = "controller.state_weights.x.resonator.gain"
    fig = sweep_figures(folder, metric="rms_position_error_m")["rms_position_error_m_vs_x-resonator-gain"]
    ax = fig.axes[0]
    _same(_by_gid(ax, "sweep:reference.omega=2"), [100, 300, 500], [0.10, 0.05, 0.03])
    _same(_by_gid(ax, "sweep:reference.omega=3"), [100], [0.20])
    _same(_by_gid(ax, "failed"), [300], [0.12])
    np.testing.assert_allclose(_by_gid(ax, "failed_nometric").get_xdata(), [500])
    assert ax.get_xlabel() == gain and ax.get_ylabel() == "rms_position_error_m [m]"

    heat = sweep_figures(folder, metric="rms_position_error_m", x=gain, y="reference.omega")
    ax = next(iter(heat.values())).axes[0]
    grid = np.ma.filled(ax.images[0].get_array().astype(float), np.nan)
    np.testing.assert_allclose(grid, [[0.10, 0.05, 0.03], [0.20, np.nan, np.nan]])
    _same(_by_gid(ax, "failed"), [1, 2], [1, 1])
    assert ax.get_ylabel() == "reference.omega [rad/s]"

    with open(folder / "metrics.csv", "a") as f:
        f.write("6,700,2.0,0.5,0.0")  # a sweep killed mid-row: the cut-off line is ignored
    ax = sweep_figures(folder, metric="rms_position_error_m")["rms_position_error_m_vs_x-resonator-gain"].axes[0]
    _same(_by_gid(ax, "sweep:reference.omega=2"), [100, 300, 500], [0.10, 0.05, 0.03])
    with pytest.raises(PlotError, match="unknown metric 'bogus'"):
        sweep_figures(folder, metric="bogus")
    with pytest.raises(PlotError, match="not a swept key"):
        sweep_figures(folder, metric="rms_position_error_m", x="plant.gravity")


def test_observer_comparison_overlays_the_estimates(runs, tmp_path):
    paths = [runs["observer"], runs["observer_fast"]]
    fig = observer_comparison_figure(paths, labels=["observer 1", "observer 2"])
    t, s1, _ = read_traces(paths[0])
    _, s2, _ = read_traces(paths[1])
    for name in ("a", "va", "b", "vb"):
        ax = _axis_with(fig, name)
        _same(_by_gid(ax, name), t, s1[name])  # state feedback: the true state is the same in both runs
        _same(_by_gid(ax, f"{name}_hat:0"), t, s1[f"{name}_hat"])
        _same(_by_gid(ax, f"{name}_hat:1"), t, s2[f"{name}_hat"])
    out = plot_observer_comparison(paths, labels=["1", "2"], out=tmp_path / "cmp.svg")
    assert out.read_bytes().startswith(b"<?xml")
    with pytest.raises(PlotError, match="no observer"):
        observer_comparison_figure([runs["observer"], runs["circle"]])


# --------------------------------------------------------------------------- CLI
runner = CliRunner()


def test_cli_plot_run_sweep_and_comparison(runs, tmp_path):
    res = runner.invoke(app, ["plot", str(runs["stopped"]), "--out", str(tmp_path / "f"), "--format", "svg"])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == sorted(f"stopped_{t}.svg" for t in TOPICS)
    folder = _write_sweep(tmp_path / "sw")
    res = runner.invoke(app, ["plot", str(folder), "--metric", "rms_position_error_m",
                              "--x", "controller.state_weights.x.resonator.gain", "--y", "reference.omega"])
    assert res.exit_code == 0, res.output
    assert (folder / "sw_rms_position_error_m_x-resonator-gain_reference-omega.png").is_file()
    res = runner.invoke(app, ["plot", str(runs["observer"]), str(runs["observer_fast"]), "--compare-observers",
                              "--out", str(tmp_path / "c"), "--label", "observer 1", "--label", "observer 2"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "c" / "observer_vs_observer_fast_observer.png").is_file()


@pytest.mark.parametrize("args, message", [
    (["plot", "nowhere.h5"], "no such run file"),
    (["plot", "{sweep}", "--metric", "bogus"], "unknown metric 'bogus'"),
    (["plot", "{sweep}"], "give --metric"),
    (["plot", "{tmp}"], "no metrics.csv"),
    (["plot", "{sweep}/metrics.csv"], "not a poledrone run file"),
    (["plot", "{sweep}", "--metric", "rms_position_error_m", "--format", "jpg"], "--format jpg"),
])
def test_cli_plot_bad_input_exits_2_with_one_line(tmp_path, args, message):
    folder = _write_sweep(tmp_path / "sw")
    args = [a.format(sweep=folder, tmp=tmp_path) for a in args]
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], res.stderr


def test_cli_plot_weights_and_run_plot(tmp_path):
    cfg = tmp_path / "quick.yaml"
    cfg.write_text("reference: {kind: setpoint}\nsimulation: {duration: 1.0}\n")
    res = runner.invoke(app, ["plot-weights", str(cfg), "--out", str(tmp_path / "w"), "--format", "pdf"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "w" / "quick_weights.pdf").read_bytes().startswith(b"%PDF")
    lqr = tmp_path / "lqr.yaml"
    lqr.write_text("controller: {kind: lqr}\n")
    res = runner.invoke(app, ["plot-weights", str(lqr), "--out", str(tmp_path / "w")])
    assert res.exit_code == 0 and "plain LQR" in res.stderr
    res = runner.invoke(app, ["run", str(cfg), "--out", str(tmp_path / "r" / "quick.h5"), "--plot"])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (tmp_path / "r").glob("*.png")) == sorted(f"quick_{t}.png" for t in TOPICS)


def _csv(path: Path, header: list[str], rows: list[list]) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    with open(path / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def test_zipped_keys_draw_one_curve(tmp_path):
    gx, gy = "controller.state_weights.x.resonator.gain", "controller.state_weights.y.resonator.gain"
    folder = _csv(tmp_path / "zip", ["id", gx, gy, "rms_position_error_m", "status", "error"],
                  [[f"p{k}", g, g, 1.0 / g, "completed", ""] for k, g in enumerate((100, 200, 400))])
    ax = next(iter(sweep_figures(folder, metric="rms_position_error_m", x=gx).values())).axes[0]
    curves = [line for line in ax.lines if str(line.get_gid()).startswith("sweep")]
    assert len(curves) == 1
    _same(curves[0], [100, 200, 400], [0.01, 0.005, 0.0025])


def test_a_whole_section_swept_is_a_swept_key(tmp_path):
    folder = _csv(tmp_path / "ref", ["id", "reference", "rms_position_error_m", "status", "error"],
                  [["a", "{'kind': 'setpoint'}", 0.01, "completed", ""], ["b", "{'kind': 'circle'}", 0.05, "completed", ""]])
    figs = sweep_figures(folder, metric="rms_position_error_m", x="reference")
    ax = next(iter(figs.values())).axes[0]
    assert ax.get_xlabel().startswith("reference")


def test_run_data_comes_from_the_config_model(tmp_path):
    import h5py

    from poledrone.plot.run import read_run

    cfg = config_from_dict({"name": "short_pole", "plant": {"pole_length": 0.8}, "reference": {"kind": "setpoint"},
                            "controller": {"kind": "lqr"}, "simulation": {"duration": 1.5}})
    path = run_experiment(cfg, out=tmp_path / "p.h5").path
    run = read_run(path)
    assert run.config == cfg
    assert (run.window_start, run.duration) == (cfg.simulation.window_start, 1.5)
    assert (run.pole_length, run.reference_kind, run.controller_kind) == (0.8, "setpoint", "lqr")
    fig = run_figures(path, topics=["pole"])["pole"]
    assert "L = 0.8 m" in fig._suptitle.get_text()
    with h5py.File(path, "a") as f:
        f.attrs["config_json"] = '{"plant": {"pole_length": -1.0}}'
    with pytest.raises(PlotError, match="config_json does not validate .*plant.pole_length"):
        read_run(path)


def test_torque_panel_is_clipped_past_the_initial_spike_and_says_so(runs):
    from poledrone.plot.run import TORQUE_PERCENTILE, TORQUE_SKIP_S

    fig = run_figures(runs["circle"], topics=["inputs"])["inputs"]
    ax = _axis_with(fig, "tau_x")
    t = _by_gid(ax, "tau_x").get_xdata()
    taus = [np.abs(_by_gid(ax, n).get_ydata()) for n in ("tau_x", "tau_y", "tau_z")]
    late = np.concatenate([q[t >= TORQUE_SKIP_S] for q in taus])
    limit = 1.2 * np.percentile(late, TORQUE_PERCENTILE)
    np.testing.assert_allclose(ax.get_ylim(), (-limit, limit), rtol=1e-12)
    assert max(q.max() for q in taus) > 2 * limit  # the spike is off the panel ...
    assert [x.get_gid() for x in ax.texts] == ["torque_clip"]  # ... and the figure says so


def test_plot_weights_defaults_to_the_runs_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(app, ["plot-weights", str(Path(__file__).parents[1] / "configs" / "circle.yaml")])
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith("wrote results/runs/") and not (tmp_path / "results" / "figures").exists()
