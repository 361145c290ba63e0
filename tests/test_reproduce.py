"""poledrone reproduce: every thesis claim is measured and the baseline table is written."""

from __future__ import annotations

import csv
import subprocess
import sys

from typer.testing import CliRunner

from conftest import CONFIGS, ROOT
from poledrone.cli import app
from poledrone.report.reproduce import SCENARIOS


def test_reproduce_writes_report_and_baseline(tmp_path):
    out, base = tmp_path / "thesis.md", tmp_path / "baseline"
    r = CliRunner().invoke(app, ["reproduce", "--out", str(out), "--configs", str(CONFIGS), "--baseline", str(base)])
    assert r.exit_code == 0, r.output
    text = out.read_text()
    for claim in ("set-point: max drone inclination", "circle: tracking error", "plain LQR on the circle",
                  "observers with noise", "constant error", "Controllability of the 25-state augmented pair: rank 25"):
        assert claim in text
    table = text.split("## The circle")[0]
    assert table.count("Agrees") >= 6  # the verdicts measured on our defaults
    rows = list(csv.DictReader(open(base / "metrics.csv")))
    assert [row["id"] for row in rows] == list(SCENARIOS)
    assert all(row["status"] == "completed" for row in rows)
    assert float(rows[SCENARIOS.index("observer_fast_noisy")]["observer_rms_error.va"]) > \
        float(rows[SCENARIOS.index("observer_slow_noisy")]["observer_rms_error.va"])


def test_committed_report_is_current_in_structure():
    text = (ROOT / "results" / "thesis.md").read_text()
    assert text.startswith("# The thesis's chapter-5 results, reproduced")
    assert "poledrone reproduce --out results/thesis.md" in text


def test_python_dash_m_works():
    r = subprocess.run([sys.executable, "-m", "poledrone", "validate", str(CONFIGS / "circle.yaml")],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 0 and "ok" in r.stdout
