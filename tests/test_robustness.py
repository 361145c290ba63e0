"""Robustness: the nonlinear confirmations of the thesis design's margins, the ladder's
computed verdicts, the report and the CLI."""

from __future__ import annotations

import json
import math

import pytest
from numpy.testing import assert_allclose
from typer.testing import CliRunner

from conftest import CONFIGS
from poledrone.cli import app
from poledrone.config.loader import load_config
from poledrone.control.design import design
from poledrone.control.margins import margins_of_design
from poledrone.report import robustness as rb
from poledrone.report.ladder import EFFECTS, Effect, Ladder, Trial
from poledrone.report.robustness_md import first_to_break, margin_claims, render

runner = CliRunner()


def trial(value, status="completed", end=15.0):
    nan = math.nan
    return Trial(value=value, overrides=(), status=status, end_time_s=end, message="", radius_error_pct=nan,
                 max_pole_tilt_deg=nan, max_tilt_deg=nan, max_rotor_thrust_N=nan, saturation_fraction=nan)


@pytest.fixture(scope="module")
def thesis():
    config = load_config(CONFIGS / "circle.yaml")
    m = margins_of_design(design(config), design_plant=config.model_plant.params(), plant=config.plant.params())
    return config, m


def test_fine_step_is_a_1_2_5_step_below_margin_over_40():
    assert_allclose(rb.fine_step(1.66e-3), 2e-5, rtol=1e-12)
    assert_allclose(rb.fine_step(3.2e-3), 5e-5, rtol=1e-12)
    assert_allclose(rb.fine_step(10.0), 1e-3, rtol=1e-12)  # capped at the default step
    for margin in (1.4e-4, 7.3e-3, 0.044):
        step = rb.fine_step(margin)
        assert step <= margin / rb.STEPS_PER_MARGIN * (1 + 1e-12) and step > margin / rb.STEPS_PER_MARGIN / 2.6


def test_the_thesis_delay_and_sample_time_margins_are_confirmed(thesis):
    config, m = thesis
    delay = rb._time_confirmation(config, margin="delay_s", value=m.delay.tau, key="controller.delay",
                                  duration=rb.DELAY_DURATION_S)
    assert delay.inside.status == "completed"
    assert delay.outside.status != "completed"
    assert delay.inside.value < m.delay.tau < delay.outside.value
    sample = rb._time_confirmation(config, margin="max_sample_time_s", value=m.sample_time.Ts,
                                   key="controller.sample_time", duration=rb.DELAY_DURATION_S)
    assert sample.confirmed and sample.inside.value < m.sample_time.Ts < sample.outside.value


def test_the_thesis_lag_margin_is_confirmed(thesis):
    config, m = thesis
    lag = rb._lag_confirmation(config, m.motor_lag.tau_m)
    assert lag.inside.status == "completed" and lag.outside.status != "completed"
    assert_allclose([lag.inside.value, lag.outside.value], [rb.INSIDE * m.motor_lag.tau_m, rb.OUTSIDE * m.motor_lag.tau_m])


def test_the_mass_margin_is_confirmed_by_a_long_hover(thesis):
    # the bounds are opened: only the loop's own growth (outside) or decay (inside) decides
    config, m = thesis
    mass = rb._mass_confirmation(config, m)
    assert mass.inside.status == "completed" and mass.inside.end_time_s == pytest.approx(rb.MASS_DURATION_S)
    assert mass.outside.status in ("pole_dropped", "diverged")  # not out_of_bounds: the bounds are 1e6 m
    assert_allclose([mass.inside.value, mass.outside.value], [rb.INSIDE * m.mass.m_hi, rb.OUTSIDE * m.mass.m_hi])


def test_the_mass_margin_breaks_slowly(thesis):
    # why the mass confirmation flies for minutes: the altitude mode past the limit e-folds in ~90 s
    config, m = thesis
    d = design(config)
    outside = rb.mass_growth_rate(config, d, rb.OUTSIDE * m.mass.m_hi)
    inside = rb.mass_growth_rate(config, d, rb.INSIDE * m.mass.m_hi)
    assert 0 < outside < 0.05 and inside < 0
    assert_allclose(rb.mass_growth_rate(config, d, m.mass.m_hi), 0.0, atol=1e-4)


def test_robustness_refuses_a_config_that_already_flies_an_effect():
    from poledrone.config.loader import ConfigError

    for sets in (["controller.delay=0.002"], ["controller.sample_time=0.002"], ["actuators={kind: rotors}"],
                 ["disturbances.wind.force=[0.1, 0, 0]"], ["actuators={kind: ideal, time_constant: 0.01}"]):
        with pytest.raises(ConfigError, match="remove"):
            rb.check_supported(load_config(CONFIGS / "circle.yaml", overrides=sets))
    rb.check_supported(load_config(CONFIGS / "circle.yaml"))  # the plain loop is fine


def test_confirmed_needs_both_runs():
    ok = rb.Confirmation("delay_s", 1.0, trial(0.95), trial(1.05, "diverged"))
    assert ok.confirmed
    assert not rb.Confirmation("delay_s", 1.0, trial(0.95), trial(1.05)).confirmed
    assert not rb.Confirmation("delay_s", 1.0, trial(0.95, "pole_dropped"), trial(1.05, "diverged")).confirmed


def test_ladder_severity_and_the_first_to_break(thesis):
    config, m = thesis
    grow = Effect("latency", "s", 0.010, "x", (0.001, 0.002, 0.005), False, lambda c, v: [])
    shrink = Effect("thrust limit", "N", 12.5, "x", (12.5, 6.0, 4.0), True, lambda c, v: [])
    a = Ladder(grow, (trial(0.001), trial(0.002, "diverged")))
    b = Ladder(shrink, (trial(12.5), trial(6.0), trial(4.0, "pole_dropped")))
    never = Ladder(grow, (trial(0.001), trial(0.002), trial(0.005)))
    assert a.breaks_at == 0.002 and a.severity == pytest.approx(0.2)
    assert b.breaks_at == 4.0 and b.severity == pytest.approx(12.5 / 4.0)
    assert never.breaks_at is None and math.isinf(never.severity)
    r = rb.DesignRobustness("d", config, m, (), (never, b, a))
    assert r.breaks_first is a
    assert "latency breaks d first: at 0.002 s, 0.2x" in first_to_break(r)
    assert "would not fly" in first_to_break(r)
    r2 = rb.DesignRobustness("d", config, m, (), (never, b))
    assert "would not fly" not in first_to_break(r2) and "1/3.12 of the plausible 12.5 N" in first_to_break(r2)
    from poledrone.report.robustness_md import _ladder_verdict

    assert _ladder_verdict(b) == "survives the plausible value, breaks at 1/3.12 of it"
    assert _ladder_verdict(Ladder(shrink, (trial(12.5), trial(6.0)))) == "flies every value tried (down to 6 N)"
    assert "No effect" in first_to_break(rb.DesignRobustness("d", config, m, (), (never,)))


def test_margin_claims_compare_with_plausible_values(thesis):
    config, m = thesis
    r = rb.DesignRobustness("circle", config, m, (), ())
    claims = {c.metric: c for c in margin_claims(r)}
    assert claims["delay margin"].verdict == "fails"  # 1.66 ms < 10 ms of latency
    assert claims["largest ZOH sample time"].verdict == "holds"  # 3.2 ms > 2 ms (500 Hz)
    assert claims["motor-lag margin"].verdict == "holds"  # 44 ms > 5 ms
    assert_allclose(claims["delay margin"].measured, m.delay.tau * 1e3)
    text = render([r], command="test")
    assert "| circle |" in text and "1.66 ms" in text


def test_effects_are_valid_config_changes():
    config = load_config(CONFIGS / "circle.yaml")
    from poledrone.config.loader import with_overrides

    for effect in EFFECTS:
        for value in effect.values:
            with_overrides(config, effect.overrides(config, value), source="test")  # raises on a bad key


def test_cli_linear_margins_json():
    result = runner.invoke(app, ["robustness", str(CONFIGS / "circle.yaml"), "--json", "--linear-only"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    m = data["margins"]
    assert_allclose(m["delay_s"], 1.6602e-3, rtol=1e-3)
    assert_allclose(m["motor_lag_s"], 44.29e-3, rtol=1e-3)
    assert_allclose(m["max_sample_time_s"], 3.204e-3, rtol=1e-3)
    assert set(m["disk"]) == {"all_loops", "loop_at_a_time"}
    assert m["mass_kg"]["low"] is None and m["mass_kg"]["high"] == pytest.approx(16.67, rel=1e-3)


def test_cli_robustness_bad_config(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant: {mass: -1}\n")
    result = runner.invoke(app, ["robustness", str(bad), "--linear-only"])
    assert result.exit_code == 2 and "plant.mass" in result.output


def test_pick_retuned_applies_its_rule(tmp_path):
    import importlib.util

    from conftest import ROOT

    spec = importlib.util.spec_from_file_location("pick_retuned", ROOT / "results" / "robustness" / "pick_retuned.py")
    pick = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pick)
    table = tmp_path / "metrics.csv"
    table.write_text(
        "id,controller.state_weights.wx,rms_position_error_m,saturation_fraction,delay_margin_s,motor_lag_margin_s,status,error\n"
        "a,1.5,nan,0.98,0.0073,0.012,pole_dropped,dropped\n"      # best margin, but it failed
        "b,2,0.0026,0.0087,0.0072,0.013,completed,\n"             # completed, saturates too often
        "c,3,0.0027,0.0019,0.0068,0.016,completed,\n"             # the pick
        "d,30,0.06,0.0,0.0024,0.039,completed,\n"                 # tracks worse than the thesis
        "e,50,0.048,0.0,0.0017,0.044,completed,\n")
    assert pick.pick(table)["id"] == "c"


def test_vehicle_table_cells(thesis):
    from poledrone.report.ladder import Scenario
    from poledrone.report.robustness_md import vehicle_table

    config, m = thesis
    ok = trial(math.nan)
    dropped = trial(math.nan, "pole_dropped", end=0.5)
    r = rb.DesignRobustness("d", config, m, (), (), vehicle=((Scenario("s1", ()), ok), (Scenario("s2", ()), dropped)))
    lines = vehicle_table([r])
    assert lines[2].startswith("| s1 | completed") and "**pole_dropped** at 0.5 s" in lines[3]


def test_tracking_needs_a_completed_run_near_the_radius():
    from dataclasses import replace

    from poledrone.report.robustness_md import TRACKS_PCT, tracks

    good = replace(trial(0.0), radius_error_pct=-7.4)
    assert tracks(good)
    assert not tracks(replace(good, radius_error_pct=224.0))  # completed, but the circle is lost
    assert not tracks(replace(good, status="pole_dropped"))
    assert not tracks(replace(good, radius_error_pct=math.nan))
    assert tracks(replace(good, radius_error_pct=-TRACKS_PCT))


def test_linear_only_report_has_no_nonlinear_sections(tmp_path):
    out = tmp_path / "r.md"
    result = runner.invoke(app, ["robustness", str(CONFIGS / "circle.yaml"), "--linear-only", "--out", str(out)])
    assert result.exit_code == 0, result.output
    text = out.read_text()
    assert "## Margins of the linearized loop" in text and "## Margins against a real vehicle" in text
    for absent in ("## Nonlinear confirmation", "## The effect ladder", "## The effects together", "margins confirmed"):
        assert absent not in text


def test_a_design_that_tracks_no_scenario_renders(thesis):
    from poledrone.report.ladder import Scenario

    config, m = thesis
    dropped = trial(math.nan, "pole_dropped", end=0.5)
    grow = Effect("latency", "s", 0.010, "x", (0.001,), False, lambda c, v: [])
    r = rb.DesignRobustness("d", config, m, (), (Ladder(grow, (trial(0.001, "diverged"),)),),
                            vehicle=((Scenario("s1", ()), dropped),))
    assert "- d: completes 0 of 1 scenarios and tracks 0." in render([r], command="test")


def test_report_names_the_set_overrides_it_was_made_with(tmp_path):
    """The report's 'Generated by' command must rebuild it: the --set items are part of it."""
    out = tmp_path / "my report.md"
    result = runner.invoke(app, ["robustness", str(CONFIGS / "circle.yaml"), "--linear-only", "--out", str(out),
                                 "--set", "controller.state_weights.wx=3", "--set", "name=circle_wx3"])
    assert result.exit_code == 0, result.output
    generated = next(line for line in out.read_text().splitlines() if line.startswith("Generated by"))
    assert (f"`poledrone robustness {CONFIGS / 'circle.yaml'} --out '{out}' --linear-only "
            "--set controller.state_weights.wx=3 --set name=circle_wx3`") in generated, generated
