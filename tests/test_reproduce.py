"""poledrone reproduce: claims are data with computed verdicts; the report says what the data say."""

from __future__ import annotations

import csv
import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose
from typer.testing import CliRunner

from conftest import CONFIGS, ROOT
from poledrone.cli import app
from poledrone.config.loader import config_from_dict, load_config
from poledrone.config.schema import ExperimentConfig, PlantConfig
from poledrone.control.design import design
from poledrone.model.names import IDX, STATE_NAMES
from poledrone.report import reproduce as reproduce_module
from poledrone.report.claims import FAILS, HOLDS, NO_DATA, PENDING, Claim, render_claims
from poledrone.report.evidence import force_inputs, force_offset_gain, reference_response, right_half_plane_real_zero
from poledrone.report.reproduce import SCENARIOS, collect
from poledrone.report.thesis import build_claims, render_report

HAS_WIND = "disturbances" in ExperimentConfig.model_fields


@pytest.fixture(scope="module")
def evidence():
    return collect(CONFIGS)


# --------------------------------------------------------------------------- claims
def test_a_claims_verdict_flips_with_its_measurement():
    c = Claim("s", "thesis", "max_abs_roll_deg", 10.0, 11.0, "<", " deg")
    assert (c.holds, c.verdict) == (True, HOLDS)
    above = dataclasses.replace(c, measured=12.0)
    assert (above.holds, above.verdict) == (False, FAILS)
    assert render_claims([c]) != render_claims([above])
    assert "**holds**" in render_claims([c])[-1] and "**fails**" in render_claims([above])[-1]
    assert "12 deg" in render_claims([above])[-1]
    band = Claim("s", "t", "ratio", 1.0, (0.8, 1.25), "in")
    assert band.holds and not dataclasses.replace(band, measured=0.6).holds
    assert not dataclasses.replace(band, comparison="outside").holds
    assert dataclasses.replace(c, measured=math.nan).verdict == NO_DATA
    assert dataclasses.replace(c, measured=None, pending="no key").verdict == PENDING
    assert "**pending** (no key)" in render_claims([dataclasses.replace(c, measured=None, pending="no key")])[-1]


def test_claims_refuse_unknown_comparisons_and_mismatched_thresholds():
    with pytest.raises(ValueError, match="unknown comparison"):
        Claim("s", "t", "m", 1.0, 2.0, "about")
    with pytest.raises(ValueError, match="pair"):
        Claim("s", "t", "m", 1.0, 2.0, "in")


def test_every_report_verdict_follows_its_measurement(evidence):
    claims = build_claims(evidence)
    assert len(claims) >= 17
    for c in claims:
        if c.holds is None:
            assert c.verdict == PENDING and not HAS_WIND, c
            continue
        lo, hi = c.threshold if isinstance(c.threshold, tuple) else (c.threshold, c.threshold)
        span = max(abs(lo), abs(hi), 1.0)
        flipped = {dataclasses.replace(c, measured=v).holds for v in (lo - 10 * span, (lo + hi) / 2, hi + 10 * span)}
        assert flipped == {True, False}, c


def test_the_report_changes_when_a_metric_changes(evidence):
    o = evidence.runs["setpoint"]
    text = render_report(evidence, out=ROOT / "thesis.md")
    assert "The per-axis angle holds but the combined tilt of the body z axis does not" in text
    steep = dataclasses.replace(o, metrics=dataclasses.replace(o.metrics, max_abs_roll_deg=12.5))
    changed = dataclasses.replace(evidence, runs={**evidence.runs, "setpoint": steep})
    claim = next(c for c in build_claims(changed) if c.thesis_text.startswith("max drone inclination"))
    assert claim.verdict == FAILS and claim.measured == 12.5
    new_text = render_report(changed, out=ROOT / "thesis.md")
    assert "The per-axis angle holds but the combined tilt" not in new_text
    assert "| 12.5 deg | **fails** |" in new_text


def test_the_report_states_the_truth(evidence):
    text = render_report(evidence, out=ROOT / "thesis.md")
    assert "internal model of a constant too" not in text
    assert "not of a constant" in text and "nothing pushes the drone" in text
    for section in ("## A constant force", "## The double filter's integral gain", "## The zero at +sqrt(g/L)",
                    "## Where the thesis gives no number", "## Numerics"):
        assert section in text
    plant = PlantConfig()
    assert f"| pole length `plant.pole_length` | {plant.pole_length:g} m (config default)" in text
    assert f"| drone mass `plant.mass` | {plant.mass:g} kg (config default)" in text
    assert "SPEC" not in text


def test_wind_rows_are_pending_without_the_wind_key(evidence):
    rows = [c for c in build_claims(evidence) if "wind" in c.scenario]
    assert len(rows) == 3
    if HAS_WIND:
        assert all(c.verdict in (HOLDS, FAILS) for c in rows)
    else:
        assert all(c.verdict == PENDING and "disturbances.wind.force" in c.pending for c in rows)


# --------------------------------------------------------------------------- linear evidence
@pytest.mark.parametrize("kind", ["fslqr", "lqr"])
@pytest.mark.parametrize("length", [1.0, 0.8])
def test_the_zero_of_x_ref_to_x_is_at_sqrt_g_over_L(kind, length):
    cfg = config_from_dict({"controller": {"kind": kind}, "plant": {"pole_length": length}})
    d = design(cfg)
    root = math.sqrt(cfg.plant.gravity / length)
    z = right_half_plane_real_zero(d)
    assert_allclose(z, root, rtol=1e-6)
    assert abs(reference_response(d, z)) < 1e-9 * abs(reference_response(d, 0.5 * root))


def test_the_linear_response_at_3_rad_s_predicts_the_plain_lqr_circle(evidence):
    o = evidence.runs["lqr_circle"]
    T = reference_response(o.design, 3j)
    assert_allclose(abs(T), o.metrics.mean_radius_m / o.config.reference.radius, rtol=0.02)
    assert_allclose(math.degrees(np.angle(T)), -o.metrics.phase_lag_deg, atol=1.0)
    assert_allclose(reference_response(evidence.runs["circle"].design, 3j), 1.0, atol=1e-9)


def test_a_constant_force_leaves_an_offset_on_x_y_only_without_integrators(evidence):
    d = evidence.runs["setpoint"].design
    B_F = force_inputs(d)
    m = evidence.runs["setpoint"].config.plant.mass
    nonzero = [{STATE_NAMES[i] for i in np.nonzero(np.abs(B_F[:, k]) > 1e-12)[0]} for k in range(3)]
    assert nonzero == [{"vx", "va"}, {"vy", "vb"}, {"vz"}]
    assert_allclose(B_F[[IDX["vx"], IDX["vy"], IDX["vz"]], [0, 1, 2]], 1.0 / m, rtol=1e-12)
    g = force_offset_gain(d)
    assert abs(g[0, 0]) > 0.1 and abs(g[1, 1]) > 0.1 and abs(g[2, 2]) < 1e-9
    assert np.abs(force_offset_gain(evidence.wind["double_filter"].design)).max() < 1e-9


def test_the_integral_gain_is_chosen_by_the_rule(evidence):
    slow = evidence.runs["setpoint"].design.closed_loop_poles[0].real
    ok = [t.integral_gain for t in evidence.trials if t.integral_mode.real <= slow]
    assert evidence.chosen_gain == min(ok)


# --------------------------------------------------------------------------- command and files
def test_reproduce_writes_report_and_baseline(tmp_path, monkeypatch, evidence):
    monkeypatch.setattr(reproduce_module, "collect", lambda configs_dir: evidence)
    out, base = tmp_path / "thesis.md", tmp_path / "baseline"
    r = CliRunner().invoke(app, ["reproduce", "--out", str(out), "--configs", str(CONFIGS), "--baseline", str(base)])
    assert r.exit_code == 0, r.output
    text = out.read_text()
    assert text.startswith("# The thesis's chapter-5 results, reproduced")
    assert f"poledrone reproduce --out {out}" in text
    rows = list(csv.DictReader(open(base / "metrics.csv")))
    assert [row["id"] for row in rows] == list(SCENARIOS)
    assert all(row["status"] == "completed" for row in rows)
    assert float(rows[SCENARIOS.index("observer_fast_noisy")]["observer_rms_error.va"]) > \
        float(rows[SCENARIOS.index("observer_slow_noisy")]["observer_rms_error.va"])


def test_committed_report_is_current_in_structure():
    text = (ROOT / "results" / "thesis.md").read_text()
    assert text.startswith("# The thesis's chapter-5 results, reproduced")
    assert "poledrone reproduce --out results/thesis.md" in text
    assert "internal model of a constant too" not in text and "SPEC" not in text
    assert "## The zero at +sqrt(g/L)" in text and "## Where the thesis gives no number" in text


def test_python_dash_m_works():
    r = subprocess.run([sys.executable, "-m", "poledrone", "validate", str(CONFIGS / "circle.yaml")],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 0 and "ok" in r.stdout


def test_wind_scenarios_use_the_scenario_configs():
    thesis = load_config(CONFIGS / "setpoint.yaml")
    ov = reproduce_module.double_filter_overrides(thesis, 20.0)
    cfg = load_config(CONFIGS / "setpoint.yaml", overrides=list(ov))
    w = cfg.controller.state_weights["x"].resonator_integrator
    assert (w.gain, w.omega, w.integral_gain) == (thesis.controller.state_weights["x"].resonator.gain,
                                                  thesis.controller.state_weights["x"].resonator.omega, 20.0)


def test_a_double_real_pole_split_by_rounding_is_printed_as_real():
    from poledrone.report.sections import _c

    assert _c(complex(-0.181, 9.573e-14)) == "-0.181"  # x and y's integrator modes, a double pole
    assert _c(complex(-0.3556, 3.123)) == "-0.3556 ± 3.123j"
    assert _c(complex(-2.0, 1e-6)) == "-2 ± 1e-06j"  # a real (if small) imaginary part is kept
    assert _c(complex(-2.0, 0.0)) == "-2"
