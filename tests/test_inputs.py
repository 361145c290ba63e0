"""Hostile and careless inputs: each is one clear line and the right exit code, never a hang or a traceback."""

from __future__ import annotations

import json
import math
import warnings

import h5py
import numpy as np
import pytest
from numpy.testing import assert_allclose
from typer.testing import CliRunner

from conftest import CONFIGS, short
from poledrone.cli import app
from poledrone.config.loader import MAX_NODES, ConfigError, load_config
from poledrone.control.design import DesignError, design

runner = CliRunner()


def invoke(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output and "internal error" not in result.output, result.output
    return result


def write(tmp_path, text: str, name: str = "c.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- YAML
def _alias_bomb(levels: int) -> str:
    lines = ["a0: &a0 [1, 2, 3, 4, 5, 6, 7, 8, 9]"]
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    return "\n".join(lines) + "\n"


def test_an_alias_bomb_is_refused_without_expanding_it(tmp_path, monkeypatch):
    import poledrone.config.yamlfile as yamlfile

    walked = []
    original = yamlfile._walk
    monkeypatch.setattr(yamlfile, "_walk", lambda *a: (walked.append(1), original(*a)))
    path = write(tmp_path, _alias_bomb(6))  # 9^7 = 4.8 million values once expanded
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert err.value.problems == [f"{path}: the YAML aliases expand to more than {MAX_NODES} values: "
                                  "refusing to expand them (write the values out)"]
    assert walked == []  # refused before the line walk


def test_nine_level_alias_bomb_through_the_cli_exits_2(tmp_path):
    r = invoke("validate", write(tmp_path, _alias_bomb(9)))
    assert r.exit_code == 2 and "aliases expand to more than" in r.stderr


def test_small_aliases_still_work(tmp_path):
    path = write(tmp_path, "plant: &p {mass: 0.6}\ndesign_plant: *p\n")
    assert load_config(path).design_plant.mass == 0.6


@pytest.mark.parametrize("text", ["plant: &p {mass: *p}\n", "simulation:\n  initial_state: &s [*s]\n"])
def test_a_recursive_alias_is_exit_2_with_its_line(tmp_path, text):
    r = invoke("validate", write(tmp_path, text))
    assert r.exit_code == 2, r.output
    assert r.stderr.strip().endswith("a YAML alias refers to a value that contains it (a recursive alias): "
                                     "write the value out")


def test_a_deeply_nested_document_is_exit_2(tmp_path):
    r = invoke("validate", write(tmp_path, "plant: " + "[" * 5000 + "]" * 5000 + "\n"))
    assert r.exit_code == 2 and r.stderr.strip().splitlines() == [f"{tmp_path / 'c.yaml'}: the YAML is nested too deeply"]


def test_a_binary_file_or_a_run_file_is_exit_2_naming_it(tmp_path):
    binary = tmp_path / "c.yaml"
    binary.write_bytes(b"plant:\n  mass: \xff\xfe\x00\x01\n")
    r = invoke("validate", binary)
    assert r.exit_code == 2 and r.stderr.strip() == (f"{binary}: not a UTF-8 text file (byte 15): "
                                                     "a config is a YAML text file")
    h5 = tmp_path / "circle.h5"
    with h5py.File(h5, "w") as f:
        f.attrs["x"] = np.arange(10)
    r = invoke("run", h5)
    assert r.exit_code == 2 and r.stderr.startswith(f"{h5}: not a UTF-8 text file (an HDF5 run file?)")


def test_a_huge_value_is_cut_in_the_error_line(tmp_path):
    r = invoke("validate", write(tmp_path, "plant: {mass: '" + "x" * 100_000 + "'}\n"))
    assert r.exit_code == 2 and len(r.stderr) < 300 and "(100002 characters)" in r.stderr
    r = invoke("validate", CONFIGS / "circle.yaml", "--set", "plant.mass=" + "y" * 100_000)
    assert r.exit_code == 2 and len(r.stderr) < 500 and r.stderr.count("characters)") == 2


# --------------------------------------------------------------------------- physical bounds and signs
@pytest.mark.parametrize("override, line", [
    ("plant.mass=1.0e308", "plant.mass: must be <= 1000.0 (got 1e+308)"),
    ("plant.mass=0", "plant.mass: must be > 0.0 (got 0)"),
    ("plant.inertia=[3.2e-3, 3.2e-3, 1e9]", "plant.inertia.2: must be <= 100.0 (got 1000000000.0)"),
    ("plant.pole_length=1e300", "plant.pole_length: must be <= 100.0 (got 1e+300)"),
    ("plant.gravity=1e300", "plant.gravity: must be <= 100.0 (got 1e+300)"),
    ("design_plant.mass=1e308", "design_plant.mass: must be <= 1000.0 (got 1e+308)"),
])
def test_physical_parameters_have_physical_bounds(override, line):
    r = invoke("run", CONFIGS / "circle.yaml", "--set", override)
    assert r.exit_code == 2 and r.stderr.strip() == f"--set {override}: {line}", r.output


@pytest.mark.parametrize("override, key", [
    ("controller.state_weights.vx=-20", "controller.state_weights.vx"),
    ("controller.state_weights.x.resonator.gain=-500", "controller.state_weights.x.resonator.gain"),
    ("controller.state_weights.z.integrator.gain=-20", "controller.state_weights.z.integrator.gain"),
    ("controller.state_weights.x={resonator_integrator: {gain: 500, omega: 3, integral_gain: -1}}",
     "controller.state_weights.x.resonator_integrator.integral_gain"),
    ("controller.input_weights.thrust=-1", "controller.input_weights.thrust"),
])
def test_negative_fslqr_weights_are_refused(override, key):
    r = invoke("run", CONFIGS / "circle.yaml", "--set", override)
    assert r.exit_code == 2 and r.stderr.strip().startswith(f"--set {override}: {key}: must be >= 0.0"), r.output


@pytest.mark.parametrize("override", ["plant.mass=999", "plant.inertia=[1e-9, 1e-9, 1e-9]", "plant.mass=1e-9",
                                      "plant.gravity=1e-9", "plant.pole_length=100"])
def test_extreme_but_valid_plants_never_end_as_internal_errors(override):
    r = invoke("design", CONFIGS / "circle.yaml", "--set", override)
    assert r.exit_code in (0, 1), r.output  # designed, or one 'error: design failed' line


@pytest.mark.parametrize("override, matrix", [
    ("controller.state_weights.vx=1e300", "Q_a"),
    ("controller.state_weights.x={resonator: {gain: 1e300, omega: 1e300}}", "A_a"),
    ("controller.state_weights.x={tf: {num: [1e300], den: [1, 1e-300]}}", "Q_a"),
])
def test_weights_too_large_to_square_are_a_design_failure_not_an_internal_error(override, matrix):
    r = invoke("run", CONFIGS / "circle.yaml", "--set", override, "--set", "simulation.duration=0.5")
    assert r.exit_code == 1 and r.stderr.startswith(f"error: design failed: {matrix} is not finite: "), r.output


def test_an_error_line_is_never_longer_than_500_characters():
    r = invoke("run", CONFIGS / "circle.yaml", "--set", "simulation.initial_state.wx=1e300",
               "--set", "simulation.duration=0.5")
    assert r.exit_code == 1 and r.stderr.startswith("error: ") and max(map(len, r.stderr.splitlines())) <= 530


# --------------------------------------------------------------------------- messages
@pytest.mark.parametrize("text, line", [
    ("plant:\n  inertia: [3.2e-3, 3.2e-3]\n", "c.yaml:2: plant.inertia: needs 3 values (got 2)"),
    ("plant:\n  inertia: [1, 1, 1, 1]\n", "c.yaml:2: plant.inertia: needs 3 values (got 4)"),
    ("reference:\n  kind: setpoint\n  position: [1]\n", "c.yaml:3: reference.position: needs 3 values (got 1)"),
])
def test_a_short_or_long_list_says_how_many_values(tmp_path, text, line):
    r = invoke("validate", write(tmp_path, text))
    assert r.exit_code == 2 and r.stderr.strip() == f"{tmp_path}/{line}", r.stderr


def test_a_misspelt_key_is_one_line_naming_the_key_it_meant(tmp_path):
    r = invoke("validate", write(tmp_path, "controller:\n  state_weights:\n    x: {resonator: {gian: 800, omega: 3}}\n"))
    assert r.exit_code == 2
    assert r.stderr.strip().splitlines() == [
        f"{tmp_path}/c.yaml:3: controller.state_weights.x.resonator.gian: unknown key (did you mean gain? it is required)"]
    r = invoke("validate", CONFIGS / "circle.yaml", "--set", "controller.state_weights.x.resonator.gian=800")
    assert r.exit_code == 2 and r.stderr.strip().splitlines() == [
        "--set controller.state_weights.x.resonator.gian=800: controller.state_weights.x.resonator.gian: unknown key"]


def test_r_a_failure_names_the_input_that_dwarfs_the_others():
    with pytest.raises(DesignError) as err:
        design(short(overrides=("controller.input_weights.thrust=1e12",)))
    assert str(err.value).startswith("R_a is numerically singular (its diagonal spans a ratio of 4e-22, below 1e-12): "
                                     "the high-frequency weight on thrust dwarfs that on tau_x, tau_y, tau_z")
    with pytest.raises(DesignError, match=r"the weight on tau_y has no high-frequency gain"):
        design(short(overrides=("controller.input_weights.tau_y=0",)))


def test_third_party_warnings_do_not_leak_from_the_design():
    config = load_config(CONFIGS / "observer_fast.yaml", overrides=["observer.poles=[-1e6, -2e6, -5e6, -1.2e7]"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any leaked warning fails the design
        d = design(config)
    np.testing.assert_allclose(np.sort(d.observer.achieved_poles.real), [-1.2e7, -5e6, -2e6, -1e6], rtol=1e-6)


def test_tolerances_file_reports_every_problem(tmp_path):
    tol = write(tmp_path, "default: {rtol: -1}\nmetrics:\n  a: {atol: x}\n  b: {foo: 1}\nbar: 2\n", "tol.yaml")
    base = CONFIGS.parent / "results" / "baseline" / "metrics.csv"
    r = invoke("compare", base, base, "--tolerances", tol)
    assert r.exit_code == 2
    assert r.stderr.strip().splitlines() == [
        f"{tol}: bar: unknown key (use default, metrics)",
        f"{tol}: default.rtol: must be a number >= 0 (got -1)",
        f"{tol}: metrics.a.atol: must be a number >= 0 (got 'x')",
        f"{tol}: metrics.b.foo: unknown key (use atol, rtol, direction)"]


# --------------------------------------------------------------------------- meaningless runs
@pytest.mark.parametrize("overrides, line", [
    (["simulation.duration=1", "simulation.dt=0.5"],
     "simulation.duration: a run needs at least 100 steps of dt (got 1.0 / 0.5 = 2)"),
    (["simulation.duration=0.001"], "simulation.duration: a run needs at least 100 steps of dt (got 0.001 / 0.001 = 1)"),
    (["reference.height=-1"], "reference.height: must be >= 0.0 (got -1)"),
    (["reference={kind: setpoint, position: [1, 1, -1]}"],
     "reference.position: z must be >= 0: the ground is at z = 0, z points up (got -1.0)"),
])
def test_runs_without_a_trajectory_are_refused(overrides, line):
    args = [a for o in overrides for a in ("--set", o)]
    r = invoke("run", CONFIGS / "circle.yaml", *args)
    assert r.exit_code == 2 and f": {line}" in r.stderr, r.output


def test_suspicious_runs_warn_on_stderr_and_in_the_file(tmp_path):
    out = tmp_path / "r.h5"
    r = invoke("run", CONFIGS / "circle.yaml", "--set", "simulation.duration=5", "--set", "simulation.dt=0.05",
               "--set", "simulation.metrics_from=4.5", "--out", out)
    assert r.exit_code == 0, r.output
    expected = ["simulation.dt = 0.05 s is coarser than 0.01 s: the traces, the pole and bounds checks and every "
                "metric see the run only every dt",
                "the evaluation window [4.5, 5] s holds 11 samples (fewer than 20): its metrics rest on a handful "
                "of points"]
    assert r.stderr.strip().splitlines() == [f"warning: {w}" for w in expected]
    with h5py.File(out) as f:
        assert json.loads(f.attrs["warnings"]) == expected
    r = invoke("validate", CONFIGS / "circle.yaml", "--set", "simulation.duration=5", "--set", "simulation.dt=0.05",
               "--set", "simulation.metrics_from=4.5")
    assert r.exit_code == 0 and r.stderr.strip().splitlines() == [f"warning: {w}" for w in expected]
    r = invoke("run", CONFIGS / "circle.yaml", "--set", "simulation.duration=1", "--out", out)
    assert r.exit_code == 0 and r.stderr == ""
    with h5py.File(out) as f:
        assert json.loads(f.attrs["warnings"]) == []


def test_a_massless_rod_warns_that_it_flies_the_point_mass_model():
    """pole_mass = 0 is the thesis's model whatever pole_kind says; a rod with a tiny mass is a rod:
    its hover's unstable pole is sqrt(3 g / 2 L), not sqrt(g / L)."""
    from poledrone.config.checks import run_warnings
    from poledrone.control.design import design

    rod = ["plant.pole_kind=uniform_rod", "simulation.duration=1"]
    r = invoke("validate", CONFIGS / "circle.yaml", *[a for o in rod for a in ("--set", o)])
    assert r.exit_code == 0
    assert r.stderr.strip().splitlines() == [
        "warning: plant.pole_kind = uniform_rod with pole_mass = 0: a massless pole is the thesis's point-mass "
        "model (a pendulum of length L), not the limit of a light rod (length 2L/3); give the rod its mass"]
    light = load_config(CONFIGS / "circle.yaml", overrides=rod + ["plant.pole_mass=1e-9"])
    assert run_warnings(light) == ()
    g, length = light.plant.gravity, light.plant.pole_length
    unstable = lambda cfg: max(np.linalg.eigvals(design(cfg).linear.A).real)
    assert_allclose(unstable(light), math.sqrt(1.5 * g / length), rtol=1e-6)
    assert_allclose(unstable(load_config(CONFIGS / "circle.yaml", overrides=rod)), math.sqrt(g / length), rtol=1e-9)
    designed = load_config(CONFIGS / "circle.yaml", overrides=["design_plant.pole_kind=uniform_rod",
                                                                 "simulation.duration=1"])
    assert [w.split(":")[0] for w in run_warnings(designed)] == ["design_plant.pole_kind = uniform_rod with pole_mass = 0"]


def test_windowed_metrics_are_nan_when_the_run_stopped_before_the_window():
    from poledrone.experiment import run_experiment

    config = short({"reference": {"kind": "setpoint"}, "simulation": {"pole_limit_deg": 0.01}}, duration=3.0)
    out = run_experiment(config, write=False)
    assert out.result.status == "pole_dropped" and out.result.end_time < config.simulation.window_start
    m = out.metrics
    for name in ("rms_position_error_m", "max_position_error_m", "max_abs_z_error_m", "final_position_error_m",
                 "settling_time_s", "overshoot_pct"):
        assert math.isnan(getattr(m, name)), name
    assert math.isfinite(m.max_pole_tilt_deg)  # whole-run metrics stay
