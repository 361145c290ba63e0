"""``poledrone reproduce``: run the thesis's chapter-5 scenarios and write results/thesis.md.

:func:`collect` flies every scenario and the extra experiments the report needs
(:class:`Evidence`); :mod:`poledrone.report.thesis` turns the evidence into claims and
sections; :func:`reproduce` writes the report and, optionally, the baseline table of the
thesis scenarios' metrics (the CI baseline: its rows are :data:`SCENARIOS` only).

Extra experiments, each a scenario config plus ``--set`` overrides (:class:`Scenario`):
the circle for 60 s and on a 0.05 m radius (is the circle's error constant?), the double
filter's integral-gain trials, and the set-point under a constant wind with the thesis
design and with the double filter.  The wind needs the ``disturbances.wind.force`` key;
a poledrone without it reports those rows as pending instead of failing.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

from ..config.loader import ConfigError, load_config
from ..config.schema import ExperimentConfig
from ..config.weights import ResonatorWeight
from ..control.design import Design, design
from ..experiment import RunOutcome, run_experiment
from .evidence import slowest_mode, slowest_real_mode

SCENARIOS = ("setpoint", "circle", "lqr_circle", "observer_slow", "observer_fast",
             "observer_slow_noisy", "observer_fast_noisy")
WINDOW_S = 3.0                       # s, windows of the circle's decay table
WIND_FORCE_N = (0.1, 0.1, 0.1)       # N, constant force on the drone (2 % of the hover weight per axis)
WIND_DURATION_S = 40.0               # s, long enough for the slowest mode (tau ~ 2.8 s) to die out
INTEGRAL_GAINS = (5.0, 10.0, 20.0, 50.0)  # candidates for the double filter's integral_gain
WIND_KEY = "disturbances"


@dataclass(frozen=True)
class Scenario:
    """A config of ``configs/`` with ``--set`` overrides, as a user would run it."""

    name: str
    base: str                          # config stem in the configs folder
    overrides: tuple[str, ...] = ()

    def command(self) -> str:
        sets = "".join(f" --set '{o}'" for o in self.overrides)
        return f"poledrone run configs/{self.base}.yaml{sets}"

    def load(self, configs_dir: Path) -> ExperimentConfig:
        return load_config(configs_dir / f"{self.base}.yaml", overrides=list(self.overrides))


def double_filter_overrides(config: ExperimentConfig, integral_gain: float) -> tuple[str, ...]:
    """Resonator + integrator on x and y: the thesis's resonators (taken from ``config``) plus
    ``integral_gain / s``."""
    out = []
    for axis in ("x", "y"):
        w = config.controller.state_weights[axis]
        if not isinstance(w, ResonatorWeight):
            raise ValueError(f"controller.state_weights.{axis}: the double filter extends a resonator")
        out.append(f"controller.state_weights.{axis}={{resonator_integrator: {{gain: {w.resonator.gain:g}, "
                   f"omega: {w.resonator.omega:g}, integral_gain: {integral_gain:g}}}}}")
    return tuple(out)


def wind_override(force: tuple[float, float, float] = WIND_FORCE_N) -> str:
    return f"{WIND_KEY}.wind.force=[{', '.join(f'{f:g}' for f in force)}]"


@dataclass(frozen=True)
class GainTrial:
    """The double filter with one integral gain: its linear loop and two nonlinear flights."""

    integral_gain: float
    design: Design
    setpoint: RunOutcome
    circle: RunOutcome

    @property
    def integral_mode(self) -> complex:
        return slowest_real_mode(self.design)


@dataclass(frozen=True)
class WindRun:
    """The set-point under a constant wind: the run, or why it could not be configured."""

    scenario: Scenario
    design: Design                     # the loop without wind (linear predictions need no wind key)
    outcome: RunOutcome | None
    pending: str = ""


@dataclass(frozen=True)
class Evidence:
    """Everything the report states, measured."""

    configs_dir: Path
    runs: dict[str, RunOutcome]        # the thesis scenarios, SCENARIOS order
    long_circle: RunOutcome            # the circle for 60 s
    small_circle: RunOutcome           # a 0.05 m circle for 30 s
    trials: tuple[GainTrial, ...]
    chosen_gain: float
    wind: dict[str, WindRun]           # "thesis", "double_filter"


def choose_integral_gain(trials: tuple[GainTrial, ...], *, thesis_slowest: complex) -> float:
    """The smallest integral gain whose integrator mode decays at least as fast as the thesis
    design's slowest mode (so rejecting a constant force takes no longer than the loop already
    takes to settle); the largest candidate if none does."""
    for t in sorted(trials, key=lambda t: t.integral_gain):
        if t.integral_mode.real <= thesis_slowest.real:
            return t.integral_gain
    return max(t.integral_gain for t in trials)


def _wind_run(configs_dir: Path, scenario: Scenario, *, without_wind: tuple[str, ...]) -> WindRun:
    plain = Scenario(scenario.name, scenario.base, without_wind)
    loop = design(plain.load(configs_dir))
    try:
        config = scenario.load(configs_dir)
    except ConfigError as exc:
        if not any(WIND_KEY in p for p in exc.problems):
            raise
        return WindRun(scenario=scenario, design=loop, outcome=None,
                       pending=f"this poledrone has no `{WIND_KEY}.wind.force` key")
    return WindRun(scenario=scenario, design=loop, outcome=run_experiment(config, write=False))


def collect(configs_dir: Path) -> Evidence:
    """Run every scenario and extra experiment the report needs."""
    runs = {name: run_experiment(load_config(configs_dir / f"{name}.yaml"), write=False) for name in SCENARIOS}
    long_circle = run_experiment(Scenario("long", "circle", ("simulation.duration=60",)).load(configs_dir), write=False)
    small_circle = run_experiment(
        Scenario("small", "circle", ("simulation.duration=30", "reference.radius=0.05")).load(configs_dir), write=False)
    thesis = runs["setpoint"].config
    trials = []
    for ki in INTEGRAL_GAINS:
        ov = double_filter_overrides(thesis, ki)
        sp, ci = (run_experiment(Scenario("trial", base, ov).load(configs_dir), write=False)
                  for base in ("setpoint", "circle"))
        trials.append(GainTrial(integral_gain=ki, design=sp.design, setpoint=sp, circle=ci))
    trials = tuple(trials)
    chosen = choose_integral_gain(trials, thesis_slowest=slowest_mode(runs["setpoint"].design))
    windy = (wind_override(), f"simulation.duration={WIND_DURATION_S:g}")
    double = double_filter_overrides(thesis, chosen)
    wind = {
        "thesis": _wind_run(configs_dir, Scenario("wind_thesis", "setpoint", windy), without_wind=windy[1:]),
        "double_filter": _wind_run(configs_dir, Scenario("wind_double_filter", "setpoint", double + windy),
                                   without_wind=double + windy[1:]),
    }
    return Evidence(configs_dir=configs_dir, runs=runs, long_circle=long_circle, small_circle=small_circle,
                    trials=trials, chosen_gain=chosen, wind=wind)


def write_baseline(runs: dict[str, RunOutcome], path: Path) -> Path:
    """The scenarios' metrics as one table (``id`` = scenario), for ``poledrone compare``."""
    rows = [{"id": name, **o.metrics.flat()} for name, o in runs.items()]
    keys = ["id", "status"] + sorted({k for r in rows for k in r} - {"id", "status"})
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(float(v)) if isinstance(v, float) else v) for k, v in r.items()})
    return path


def reproduce(*, configs_dir: Path, out: Path, baseline_dir: Path | None = None) -> Path:
    """Run every scenario, write the markdown report (and optionally the baseline table)."""
    from .thesis import render_report

    evidence = collect(configs_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render_report(evidence, out=out), encoding="utf-8")
    if baseline_dir is not None:
        write_baseline(evidence.runs, baseline_dir / "metrics.csv")
    return out
