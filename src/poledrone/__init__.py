"""poledrone: experiment runner for the frequency-shaped LQR of a pole-balancing quadcopter.

The public entry points are importable from here; each is loaded on first use, so
``import poledrone`` stays cheap::

    from poledrone import load_config, run_experiment
    outcome = run_experiment(load_config("configs/circle.yaml"), write=False)
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_PUBLIC = {
    "load_config": "poledrone.config.loader",
    "ExperimentConfig": "poledrone.config.schema",
    "linearize": "poledrone.model.plant",
    "design": "poledrone.control.design",
    "simulate": "poledrone.sim.simulate",
    "compute_metrics": "poledrone.results.metrics",
    "write_run": "poledrone.results.runfile",
    "run_experiment": "poledrone.experiment",
}
__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str):
    if name in _PUBLIC:
        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'poledrone' has no attribute {name!r}")
