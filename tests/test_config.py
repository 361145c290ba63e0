"""Config schema (poledrone.config.schema) and YAML loading / ``--set`` overrides (poledrone.config.loader).

Every error must come back as a :class:`ConfigError` whose line reads
``FILE:LINE: key.path: message``; the tests check the file, the line, the key path and
the gist of the message, and that one problem gives exactly one line.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from numpy.testing import assert_allclose

from poledrone.config.schema import (
    CircleReference,
    ExperimentConfig,
    FSLQRConfig,
    IntegratorWeight,
    LeadWeight,
    LQRConfig,
    ResonatorWeight,
    SetpointReference,
    TfWeight,
)
from poledrone.config.loader import ConfigError, config_from_dict, load_config, parse_override


# --------------------------------------------------------------------------- helpers
def write(tmp_path: Path, text: str, name: str = "bad.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def single_problem(path: Path, **kwargs) -> str:
    """Load ``path`` expecting a ConfigError with exactly one one-line problem; return it."""
    with pytest.raises(ConfigError) as info:
        load_config(path, **kwargs)
    problems = info.value.problems
    assert len(problems) == 1, problems
    line = problems[0]
    assert "\n" not in line
    assert str(info.value) == line
    return line


def assert_located(line: str, path: Path, lineno: int, key: str) -> str:
    """Check ``FILE:LINE: key: ...`` and return the message part."""
    prefix = f"{path}:{lineno}: {key}: "
    assert line.startswith(prefix), f"{line!r} does not start with {prefix!r}"
    return line[len(prefix):]


# --------------------------------------------------------------------------- defaults
def test_minimal_file_gets_thesis_defaults(tmp_path):
    path = write(tmp_path, "reference: {kind: circle}\n", name="minimal_run.yaml")
    cfg = load_config(path)
    assert isinstance(cfg, ExperimentConfig)
    assert cfg.name == "minimal_run"

    ctrl = cfg.controller
    assert isinstance(ctrl, FSLQRConfig)
    assert ctrl.kind == "fslqr"
    assert ctrl.feedback == "state"
    for axis in ("x", "y"):
        w = ctrl.state_weights[axis]
        assert isinstance(w, ResonatorWeight)
        assert_allclose([w.resonator.gain, w.resonator.omega], [500.0, 3.0], rtol=0, atol=0)
    wz = ctrl.state_weights["z"]
    assert isinstance(wz, IntegratorWeight)
    assert_allclose(wz.integrator.gain, 20.0, rtol=0, atol=0)
    constants = {"vx": 20, "vy": 20, "vz": 20, "roll": 70, "pitch": 70, "yaw": 70,
                 "wx": 50, "wy": 50, "wz": 50, "a": 70, "va": 70, "b": 70, "vb": 70}
    for name, value in constants.items():
        assert isinstance(ctrl.state_weights[name], float), name
        assert_allclose(ctrl.state_weights[name], value, rtol=0, atol=0)
    assert len(ctrl.state_weights) == 16
    assert set(ctrl.input_weights) == {"thrust", "tau_x", "tau_y", "tau_z"}
    for name, w in ctrl.input_weights.items():
        assert isinstance(w, LeadWeight), name
        assert_allclose([w.lead.zero_tau, w.lead.pole_tau], [0.03, 0.0015], rtol=0, atol=0)

    assert_allclose(cfg.plant.mass, 0.5, rtol=0, atol=0)
    assert_allclose(cfg.plant.inertia, (3.2e-3, 3.2e-3, 5.5e-3), rtol=0, atol=0)
    assert_allclose(cfg.plant.pole_length, 1.0, rtol=0, atol=0)
    assert_allclose(cfg.plant.gravity, 9.81, rtol=0, atol=0)
    assert cfg.design_plant is None
    assert cfg.model_plant == cfg.plant
    assert cfg.observer is None

    ref = cfg.reference
    assert isinstance(ref, CircleReference)
    assert_allclose([ref.radius, ref.omega, ref.height], [0.5, 3.0, 1.0], rtol=0, atol=0)
    assert_allclose(ref.center, (0.0, 0.0), rtol=0, atol=0)


def test_name_from_file_overrides_only_when_missing(tmp_path):
    assert load_config(write(tmp_path, "reference: {kind: circle}\n", "stem_a.yaml")).name == "stem_a"
    named = write(tmp_path, "name: explicit\nreference: {kind: circle}\n", "stem_b.yaml")
    assert load_config(named).name == "explicit"


def test_partial_weights_are_merged_with_defaults(tmp_path):
    path = write(tmp_path, "reference: {kind: circle}\ncontroller:\n  state_weights:\n    vx: 7\n"
                           "  input_weights:\n    thrust: 3\n")
    ctrl = load_config(path).controller
    assert_allclose(ctrl.state_weights["vx"], 7.0, rtol=0, atol=0)
    assert_allclose(ctrl.state_weights["vy"], 20.0, rtol=0, atol=0)
    assert isinstance(ctrl.state_weights["x"], ResonatorWeight)
    assert_allclose(ctrl.input_weights["thrust"], 3.0, rtol=0, atol=0)
    assert isinstance(ctrl.input_weights["tau_x"], LeadWeight)


def test_setpoint_reference_defaults(tmp_path):
    cfg = load_config(write(tmp_path, "reference: {kind: setpoint}\n"))
    assert isinstance(cfg.reference, SetpointReference)
    assert_allclose(cfg.reference.position, (1.0, 1.0, 1.0), rtol=0, atol=0)


def test_lqr_kind_defaults(tmp_path):
    cfg = load_config(write(tmp_path, "reference: {kind: circle}\ncontroller: {kind: lqr}\n"))
    assert isinstance(cfg.controller, LQRConfig)
    assert_allclose(cfg.controller.q["x"], 400.0, rtol=0, atol=0)
    assert_allclose(cfg.controller.q["roll"], 70.0**2, rtol=0, atol=0)
    assert_allclose(list(cfg.controller.r.values()), [2.0] * 4, rtol=0, atol=0)


def test_valid_observer_with_complex_pair(tmp_path):
    cfg = load_config(write(tmp_path, "reference: {kind: circle}\ncontroller: {feedback: observer}\n"
                                      "observer:\n  poles: [[-1, 2], [-1, -2], -3, -4]\n"))
    assert_allclose(cfg.observer.pole_values(), [-1 + 2j, -1 - 2j, -3, -4], rtol=0, atol=0)


def test_empty_file_is_all_defaults(tmp_path):
    cfg = load_config(write(tmp_path, "", "empty.yaml"))
    assert cfg.name == "empty"
    assert isinstance(cfg.controller, FSLQRConfig)


def test_config_is_frozen(tmp_path):
    cfg = load_config(write(tmp_path, "reference: {kind: circle}\n"))
    with pytest.raises(Exception):
        cfg.plant.mass = 2.0  # type: ignore[misc]


# --------------------------------------------------------------------------- value errors
@pytest.mark.parametrize(
    "text, lineno, key, pattern",
    [
        ("plant:\n  mass: -1.0\n", 2, "plant.mass", r"must be > 0(\.0)? \(got -1\.0\)"),
        ("simulation:\n  dt: 0\n", 2, "simulation.dt", r"must be > 0"),
        ('plant:\n  mass: "0.5"\n', 2, "plant.mass", r"must be a number \(got '0\.5'\)"),
        ("plant:\n  mass: .nan\n", 2, "plant.mass", r"finite"),
        ("plant:\n  gravity: .inf\n", 2, "plant.gravity", r"finite"),
        ("plant:\n  mass: -.inf\n", 2, "plant.mass", r"finite|> 0"),
        ("plant:\n  mass: true\n", 2, "plant.mass", r"must be a number"),
        ("plant:\n  inertia: [1.0e-3, -1.0, 1.0e-3]\n", 2, "plant.inertia.1", r"must be > 0"),
        ("plant:\n  inertia: ['1.0e-3', 1.0, 1.0]\n", 2, "plant.inertia.0", r"must be a number"),
        ("foo: 1\n", 1, "foo", r"unknown key"),
        ("reference: {kind: circle}\nplant:\n  mas: 1\n", 3, "plant.mas", r"unknown key"),
        ("reference:\n  kind: circle\n  colour: red\n", 3, "reference.colour", r"unknown key"),
        ("reference:\n  kind: circle\n  omega: -1\n", 3, "reference.omega", r"must be >= 0"),
        ("reference:\n  kind: circle\n  radius: 0\n", 3, "reference.radius", r"must be > 0"),
        ("reference:\n  kind: circle\n  radius: -0.5\n", 3, "reference.radius", r"must be > 0"),
        ("observer:\n  poles: [-1, -2, -3]\n", 2, "observer.poles", r"at least 4"),
        ("observer:\n  poles: [-1, -2, -3, -4, -5]\n", 2, "observer.poles", r"at most 4"),
        ("observer:\n  poles: [-1, -2, 3, -4]\n", 2, "observer.poles", r"negative real part.*3"),
        ("observer:\n  poles: [-1, -2, 0, -4]\n", 2, "observer.poles", r"negative real part"),
        ("observer:\n  poles: [[0.5, 1], [0.5, -1], -3, -4]\n", 2, "observer.poles", r"negative real part"),
        ("observer:\n  poles: [[-1, 2], -2, -3, -4]\n", 2, "observer.poles", r"\[-1, 2\].*conjugate"),
        ("observer:\n  poles: [[-1, 2], [-1, 2], -3, -4]\n", 2, "observer.poles", r"conjugate"),
        ("controller:\n  state_weights:\n    x: {tf: {num: [1, 0, 0], den: [1, 2]}}\n", 3,
         "controller.state_weights.x.tf", r"proper.*2.*1"),
        ("controller:\n  state_weights:\n    x:\n      tf: {num: [1], den: [0, 1]}\n", 4,
         "controller.state_weights.x.tf.den", r"leading coefficient"),
        ("controller:\n  input_weights:\n    thrust: {tf: {num: [1, 0], den: [0]}}\n", 3,
         "controller.input_weights.thrust.tf.den", r"leading coefficient"),
        ("controller:\n  state_weights:\n    x:\n      resonator: {gain: 1, omega: -3}\n", 4,
         "controller.state_weights.x.resonator.omega", r"must be >= 0"),
        ("controller:\n  state_weights:\n    x: {foo: {gain: 1}}\n", 3,
         "controller.state_weights.x", r"state weight is a number or one of"),
        ("controller:\n  state_weights:\n    q: 1\n", 3, "controller.state_weights.q", r"must be one of"),
        ("controller:\n  input_weights:\n    tau_x:\n      lead: {zero_tau: 0.03, pole_tau: 0}\n", 4,
         "controller.input_weights.tau_x.lead.pole_tau", r"must be > 0"),
        ("controller:\n  kind: lqr\n  q:\n    x: -1\n", 4, "controller.q.x", r"must be >= 0"),
        ("controller:\n  kind: lqr\n  r:\n    thrust: 0\n", 4, "controller.r.thrust", r"must be > 0"),
        ("simulation:\n  pole_limit_deg: 90\n", 2, "simulation.pole_limit_deg", r"must be < 90"),
    ],
)
def test_value_errors_name_file_line_and_key(tmp_path, text, lineno, key, pattern):
    path = write(tmp_path, text)
    message = assert_located(single_problem(path), path, lineno, key)
    assert re.search(pattern, message), message


def test_negative_mass_message_exact(tmp_path):
    path = write(tmp_path, "reference: {kind: circle}\nname: x\nplant: {mass: -1.0}\n")
    line = single_problem(path)
    assert re.fullmatch(re.escape(f"{path}:3: plant.mass: must be > ") + r"0(\.0)? \(got -1\.0\)", line), line


def test_duration_shorter_than_dt(tmp_path):
    path = write(tmp_path, "simulation:\n  duration: 0.0001\n  dt: 0.001\n")
    line = single_problem(path)
    assert line.startswith(f"{path}:")
    assert re.match(re.escape(str(path)) + r":[12]: simulation(\.duration)?: ", line), line
    assert "duration" in line and "dt" in line


def test_duration_shorter_than_dt_points_at_duration(tmp_path):
    path = write(tmp_path, "name: d\nsimulation:\n  dt: 0.001\n  duration: 0.0001\n")
    assert_located(single_problem(path), path, 4, "simulation.duration")


def test_unknown_controller_kind(tmp_path):
    path = write(tmp_path, "reference: {kind: circle}\ncontroller:\n  kind: pid\n")
    line = single_problem(path)
    assert re.match(re.escape(str(path)) + r":[23]: controller(\.kind)?: ", line), line
    assert "fslqr" in line and "lqr" in line


def test_unknown_reference_kind(tmp_path):
    path = write(tmp_path, "name: r\nreference:\n  kind: square\n")
    line = single_problem(path)
    assert re.match(re.escape(str(path)) + r":[23]: reference(\.kind)?: ", line), line
    assert "setpoint" in line and "circle" in line


def test_missing_reference_kind_is_an_error(tmp_path):
    path = write(tmp_path, "reference:\n  radius: 0.5\n")
    line = single_problem(path)
    assert line.startswith(f"{path}:")
    assert "reference" in line


def test_observer_feedback_without_observer_section(tmp_path):
    path = write(tmp_path, "reference: {kind: circle}\ncontroller:\n  feedback: observer\n")
    line = single_problem(path)
    assert re.match(re.escape(str(path)) + r":\d+: ", line), line
    assert "controller.feedback" in line
    assert "observer" in line.split("controller.feedback", 1)[1]


def test_observer_feedback_error_points_at_feedback_key(tmp_path):
    path = write(tmp_path, "name: f\nreference: {kind: circle}\ncontroller:\n  feedback: observer\n")
    assert_located(single_problem(path), path, 4, "controller.feedback")


def test_nan_observer_pole_is_one_problem(tmp_path):
    path = write(tmp_path, "observer:\n  poles: [.nan, -2, -3, -4]\n")
    message = assert_located(single_problem(path), path, 2, "observer.poles.0")
    assert "finite" in message


# --------------------------------------------------------------------------- YAML level
def test_duplicate_keys_name_both_lines(tmp_path):
    path = write(tmp_path, "reference: {kind: circle}\nplant:\n  mass: 1.0\n  mass: 2.0\n")
    message = assert_located(single_problem(path), path, 4, "plant.mass")
    assert "duplicate" in message
    assert re.search(r"\b3\b", message), message


def test_duplicate_top_level_section(tmp_path):
    path = write(tmp_path, "reference:\n  kind: circle\nplant:\n  mass: 1\nreference:\n  kind: setpoint\n")
    message = assert_located(single_problem(path), path, 5, "reference")
    assert "duplicate" in message and re.search(r"\b1\b", message)


@pytest.mark.parametrize(
    "text, lineno, column",
    [
        ("reference: {kind: circle}\nplant:\n  mass: 1: 2\n", 3, 10),
        ("plant:\n  mass: 1\n\tgravity: 9\n", 3, 1),
        ("reference: {kind: circle\nplant: {}\n", 2, 6),
    ],
)
def test_yaml_syntax_error_names_line_and_column(tmp_path, text, lineno, column):
    path = write(tmp_path, text)
    line = single_problem(path)
    assert line.startswith(f"{path}:{lineno}:{column}: "), line
    assert "syntax" in line.lower()


def test_non_mapping_file(tmp_path):
    path = write(tmp_path, "- 1\n- 2\n")
    line = single_problem(path)
    assert line.startswith(f"{path}:1: ")
    assert "mapping" in line


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path / "nope.yaml")
    assert str(tmp_path / "nope.yaml") in info.value.problems[0]


def test_several_problems_give_several_lines(tmp_path):
    path = write(tmp_path, "plant:\n  mass: -1\n  gravity: 0\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    problems = sorted(info.value.problems)
    assert len(problems) == 2
    assert problems[0].startswith(f"{path}:2: plant.mass: ")
    assert problems[1].startswith(f"{path}:3: plant.gravity: ")


# --------------------------------------------------------------------------- overrides
@pytest.fixture
def minimal(tmp_path) -> Path:
    return write(tmp_path, "reference: {kind: circle}\n", "minimal.yaml")


def test_override_nested_default_field(minimal):
    cfg = load_config(minimal, overrides=["controller.state_weights.x.resonator.gain=800"])
    wx = cfg.controller.state_weights["x"]
    assert isinstance(wx, ResonatorWeight)
    assert_allclose([wx.resonator.gain, wx.resonator.omega], [800.0, 3.0], rtol=0, atol=0)
    wy = cfg.controller.state_weights["y"]
    assert_allclose([wy.resonator.gain, wy.resonator.omega], [500.0, 3.0], rtol=0, atol=0)
    assert cfg.name == "minimal"


def test_override_switches_controller_kind(minimal):
    cfg = load_config(minimal, overrides=["controller.kind=lqr"])
    assert isinstance(cfg.controller, LQRConfig)
    assert_allclose(cfg.controller.q["x"], 400.0, rtol=0, atol=0)
    assert_allclose([cfg.controller.r[u] for u in ("thrust", "tau_x", "tau_y", "tau_z")], [2.0] * 4,
                    rtol=0, atol=0)


def test_override_kind_from_file_with_other_kind_fields(tmp_path):
    path = write(tmp_path, "reference: {kind: circle}\ncontroller:\n  state_weights: {vx: 3}\n")
    cfg = load_config(path, overrides=["controller.kind=lqr", "controller.q.x=10"])
    assert isinstance(cfg.controller, LQRConfig)
    assert_allclose([cfg.controller.q["x"], cfg.controller.q["vx"]], [10.0, 400.0], rtol=0, atol=0)


def test_override_reference_kind(minimal):
    cfg = load_config(minimal, overrides=["reference.kind=setpoint"])
    assert isinstance(cfg.reference, SetpointReference)
    assert_allclose(cfg.reference.position, (1.0, 1.0, 1.0), rtol=0, atol=0)


def test_override_yaml_values(minimal):
    cfg = load_config(minimal, overrides=["plant.inertia=[1.0e-3, 2.0e-3, 3.0e-3]", "plant.mass=0.7",
                                          "controller.state_weights.z={tf: {num: [20], den: [1, 0]}}"])
    assert_allclose(cfg.plant.inertia, (1e-3, 2e-3, 3e-3), rtol=0, atol=0)
    assert_allclose(cfg.plant.mass, 0.7, rtol=0, atol=0)
    assert isinstance(cfg.controller.state_weights["z"], TfWeight)


def test_exponent_without_dot_is_a_number(tmp_path):
    cfg = load_config(write(tmp_path, "reference: {kind: circle}\nsimulation:\n  dt: 1e-3\n"))
    assert_allclose(cfg.simulation.dt, 1e-3, rtol=0, atol=0)


def test_override_later_wins(minimal):
    cfg = load_config(minimal, overrides=["plant.mass=2", "plant.mass=3"])
    assert_allclose(cfg.plant.mass, 3.0, rtol=0, atol=0)


@pytest.mark.parametrize(
    "override, pattern",
    [
        ("plant.mass=abc", r"plant\.mass: must be a number \(got 'abc'\)"),
        ("plant.mass=-2", r"plant\.mass: must be > 0"),
        ("plant.mass=.nan", r"plant\.mass: .*finite"),
        ("plant.mass=", r"plant\.mass: must be a number"),
        ("plant.mas=1", r"plant\.mas: unknown key"),
        ("nonexistent.foo=1", r"nonexistent: unknown key"),
        ("plant.mass=[1", r"not valid YAML"),
        ("plant.mass.x=1", r"plant\.mass is not a mapping"),
        ("simulation.dt=100", r"simulation.*duration"),
        ("controller.kind=pid", r"controller"),
        ("observer.poles=[-1, -2, -3]", r"observer\.poles: needs at least 4"),
    ],
)
def test_bad_override_is_reported_as_set(minimal, override, pattern):
    line = single_problem(minimal, overrides=[override])
    assert line.startswith(f"--set {override}: "), line
    assert re.search(pattern, line), line


def test_override_without_equals(minimal):
    line = single_problem(minimal, overrides=["plant.mass"])
    assert line.startswith("--set plant.mass")
    assert "key.path=value" in line
    with pytest.raises(ConfigError):
        parse_override("plant.mass")


@pytest.mark.parametrize("text", ["=1", "plant..mass=1", ".mass=1"])
def test_override_empty_key(text):
    with pytest.raises(ConfigError) as info:
        parse_override(text)
    assert info.value.problems[0].startswith(f"--set {text}")


def test_override_value_with_a_duplicate_key_is_refused():
    """``--set 'plant={mass: 1, mass: 2}'``: a duplicate key is an error, as in a file, not last-wins."""
    with pytest.raises(ConfigError) as info:
        parse_override("plant={mass: 1.0, mass: 2.0}")
    assert info.value.problems == ["--set plant={mass: 1.0, mass: 2.0}: plant.mass: duplicate key"]
    with pytest.raises(ConfigError):
        config_from_dict({}, overrides=["controller.q={x: 1.0, vx: 2.0, x: 3.0}"])


def test_file_stem_that_is_not_a_run_name_says_so(tmp_path):
    """``name`` defaults to the file's stem: a stem with a space is refused naming the file, not line 1."""
    path = write(tmp_path, "reference: {kind: circle}\n", name="my circle.yaml")
    line = single_problem(path)
    assert line.startswith(f"{path}: name: "), line
    assert "'my circle'" in line and "file name" in line and "name:" in line.split("name: ", 1)[1], line
    assert load_config(path, overrides=["name=my_circle"]).name == "my_circle"
    named = write(tmp_path, "name: ok_name\nreference: {kind: circle}\n", name="my circle 2.yaml")
    assert load_config(named).name == "ok_name"
    long = write(tmp_path, "reference: {kind: circle}\n", name="a" * 129 + ".yaml")  # valid letters, too many
    assert "at most 128 characters" in single_problem(long)


def test_parse_override_value_is_yaml():
    ov = parse_override("observer.poles=[-1, [-2, 1], [-2, -1], -3]")
    assert ov.path == ("observer", "poles")
    assert ov.value == [-1, [-2, 1], [-2, -1], -3]
    assert parse_override("a.b=x=y").value == "x=y"


def test_override_revalidation_catches_cross_field(minimal):
    line = single_problem(minimal, overrides=["controller.feedback=observer"])
    assert line.startswith("--set controller.feedback=observer: ")
    assert "observer" in line
    cfg = load_config(minimal, overrides=["controller.feedback=observer", "observer.poles=[-1, -2, -5, -12]"])
    assert cfg.controller.feedback == "observer"
    assert_allclose(cfg.observer.pole_values(), [-1, -2, -5, -12], rtol=0, atol=0)


def test_bad_override_attributed_to_the_override_that_set_it(minimal):
    line = single_problem(minimal, overrides=["plant.mass=2", "plant.mass=-1"])
    assert line.startswith("--set plant.mass=-1: plant.mass: "), line


def test_config_from_dict_matches_file(tmp_path):
    from_file = load_config(write(tmp_path, "name: same\nplant: {mass: 0.6}\nreference: {kind: circle}\n"))
    from_dict = config_from_dict({"name": "same", "plant": {"mass": 0.6}, "reference": {"kind": "circle"}})
    assert from_file == from_dict
    with pytest.raises(ConfigError) as info:
        config_from_dict({"plant": {"mass": -1.0}})
    assert info.value.problems[0].startswith("<config>: plant.mass: ")


@pytest.mark.parametrize("overrides, key, text", [
    (["observer.poles=[-5, -5, -5, -10]"], "observer.poles", "repeated more than twice"),
    (["simulation.initial_state={a: 0.9}"], "simulation.initial_state.a", "past pole_limit_deg"),
    (["simulation.initial_state={x: 20}"], "simulation.initial_state.x", "outside simulation.bounds.x"),
    (["simulation.initial_state={pitch: 1.6}"], "simulation.initial_state.pitch", "pi/2"),
    (["simulation.duration=1e7"], "simulation.duration", "at most"),
    (["simulation.duration=0.0015"], "simulation.duration", "whole number of dt"),
    (["noise.signals.a={psd: 1e-4, sample_time: 1e-6}"], "noise.signals.a.sample_time", ">= simulation.dt"),
    (["name=../../etc/x"], "name", "letters, digits"),
])
def test_inputs_that_cannot_run_are_config_errors(overrides, key, text):
    from poledrone.config.loader import config_from_dict

    with pytest.raises(ConfigError) as info:
        config_from_dict({"observer": {"poles": [-1.0, -2.0, -5.0, -12.0]}}, overrides=overrides)
    assert len(info.value.problems) == 1
    line = info.value.problems[0]
    assert line.startswith(f"--set {overrides[-1]}: {key}: ") and text in line, line
