"""Shared fixtures: short experiments so the suite stays fast."""

from __future__ import annotations

from pathlib import Path

import pytest

from poledrone.config.loader import config_from_dict

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def short(data: dict | None = None, *, duration: float = 2.0, overrides: tuple[str, ...] = ()):
    """A validated config with a short duration (s)."""
    data = dict(data or {})
    sim = dict(data.get("simulation", {}))
    sim.setdefault("duration", duration)
    data["simulation"] = sim
    data.setdefault("name", "test")
    return config_from_dict(data, overrides=overrides)


@pytest.fixture
def configs_dir() -> Path:
    return CONFIGS
