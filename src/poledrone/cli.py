"""Command-line interface: a thin typer layer over the library.

Each command loads the config, calls one library function and maps errors to exit
codes: 0 success, 1 a design or run that failed on a valid config, 2 a bad config or
usage.  Every problem is one line on stderr; a traceback reaching the user is a bug.
"""

from __future__ import annotations

import gc

# Importing typer, pydantic and the schema makes objects that live as long as the process: the
# garbage collector does not walk them (about 12 ms of passes); frozen, they stay out of its later
# passes too (they are still freed when unreferenced).  Its state is restored afterwards.
_collecting = gc.isenabled()
gc.disable()
try:
    import json
    from pathlib import Path
    from typing import Annotated, Optional

    import typer

    from .cli_errors import fail, guarded
    from .cli_output import clean, design_summary, err, print_design, print_margins, print_run
    from .config.loader import load_config, resolved_dict
finally:
    gc.freeze()
    if _collecting:
        gc.enable()

app = typer.Typer(
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    no_args_is_help=True,
    help="poledrone: FS-LQR experiments on a pole-balancing quadcopter (thesis reproduction).",
)

ConfigArg = Annotated[Path, typer.Argument(help="Experiment config (YAML).", show_default=False)]
SetOpt = Annotated[
    Optional[list[str]],
    typer.Option("--set", help="Override a config key: key.path=value (value parsed as YAML). Repeatable."),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]


def _announce_compilation() -> None:
    """Say on stderr when the simulation kernels compile (a cold numba cache: seconds)."""
    from .sim.numba_cache import announce_compilation

    announce_compilation()


def _load(config: Path, overrides: list[str] | None):
    return load_config(config, overrides=tuple(overrides or ()))


@app.command()
@guarded
def design(config: ConfigArg, json_out: JsonOpt = False, set_: SetOpt = None) -> None:
    """Design the controller and observer; print the analysis and the closed-loop poles."""
    from .control.design import design as make_design

    d = make_design(_load(config, set_))
    if json_out:
        print(json.dumps(design_summary(d)))
    else:
        print_design(d)


@app.command()
@guarded
def validate(
    config: ConfigArg,
    show: Annotated[bool, typer.Option("--show", help="Print the resolved config (YAML).")] = False,
    set_: SetOpt = None,
) -> None:
    """Check a config without designing."""
    import yaml

    from .config.checks import run_warnings

    cfg = _load(config, set_)
    for line in run_warnings(cfg):
        err(f"warning: {line}")
    if show:
        print(yaml.safe_dump(resolved_dict(cfg), sort_keys=False), end="")
    else:
        print(f"{config}: ok ({cfg.name})")


@app.command()
@guarded
def run(
    config: ConfigArg,
    out: Annotated[Optional[Path], typer.Option("--out", help="HDF5 output (default results/runs/<name>.h5).")] = None,
    json_out: JsonOpt = False,
    plot: Annotated[bool, typer.Option("--plot", help="Also write the run's figures beside its file.")] = False,
    set_: SetOpt = None,
) -> None:
    """Design, simulate the nonlinear closed loop, write the HDF5 file and print the metrics."""
    from .config.checks import run_warnings
    from .experiment import run_experiment
    from .results.atomic import check_file_path
    from .shell import check_interrupted

    cfg = _load(config, set_)
    if out is not None:
        check_file_path(out)  # a folder given for the file: said before the run, not after it
    for line in run_warnings(cfg):
        err(f"warning: {line}")
    _announce_compilation()
    outcome = run_experiment(cfg, out=out)
    try:
        check_interrupted()  # a Ctrl-C that a library swallowed on the way still interrupts the run
        _report_run(outcome, json_out=json_out, plot=plot)
        check_interrupted()
    except KeyboardInterrupt:  # interrupted after the file was renamed into place: the run is not kept
        outcome.path.unlink(missing_ok=True)
        raise
    if outcome.result.status != "completed":
        fail(1, f"error: run {outcome.result.status}: {outcome.result.message}")


def _report_run(outcome, *, json_out: bool, plot: bool) -> None:
    print_run(outcome, json_out=json_out)
    if plot:
        _collect_from_here()  # figures are reference cycles (see main)
        from .plot.run import plot_run

        for path in plot_run(outcome.path, out_dir=outcome.path.parent):
            err(f"figure {path}")


@app.command()
@guarded
def reproduce(
    out: Annotated[Path, typer.Option("--out", help="Markdown report.")] = Path("results/thesis.md"),
    configs: Annotated[Path, typer.Option("--configs", help="Folder with the thesis's scenario configs.")] = Path("configs"),
    baseline: Annotated[Optional[Path], typer.Option("--baseline", help="Also write the scenarios' metrics table (metrics.csv) in this folder.")] = None,
) -> None:
    """Run the thesis's scenarios and write the claim-by-claim comparison."""
    from .report.reproduce import reproduce as make_report

    _announce_compilation()
    path = make_report(configs_dir=configs, out=out, baseline_dir=baseline)
    print(f"wrote {path}")


# ---- robustness (poledrone.report.robustness) ----
@app.command()
@guarded
def robustness(
    configs: Annotated[list[Path], typer.Argument(help="One or more experiment configs (designs side by side).",
                                                  show_default=False)],
    json_out: JsonOpt = False,
    out: Annotated[Optional[Path], typer.Option("--out", help="Write the markdown report (and its figure beside it).")] = None,
    linear_only: Annotated[bool, typer.Option("--linear-only", help="Margins only: no nonlinear confirmations or "
                                                                    "effect ladder (seconds instead of a minute).")] = False,
    set_: SetOpt = None,
) -> None:
    """Margins of each design (delay, motor lag, sample time, disk, mass), confirmed by nonlinear runs, and
    the effect ladder: which reality effect breaks the design first."""
    from .report.robustness import robustness as assess_all
    from .report.robustness_md import write_report

    if not linear_only:
        _announce_compilation()
    designs = assess_all([_load(c, set_) for c in configs], nonlinear=not linear_only)
    if out is not None:
        import shlex

        # the command that rebuilds this report, --set items included
        command = shlex.join(["poledrone", "robustness", *map(str, configs), "--out", str(out),
                              *(["--linear-only"] if linear_only else []),
                              *(arg for item in set_ or () for arg in ("--set", item))])
        for path in write_report(designs, out=out, command=command):
            err(f"wrote {path}")
    if json_out:
        print(json.dumps(clean([r.summary() for r in designs] if len(designs) > 1 else designs[0].summary())))
    elif out is None:
        print_margins(designs)


# ---- sweep (poledrone.sweep) ----
@app.command()
@guarded
def sweep(
    config: ConfigArg,
    grid: Annotated[Optional[list[str]], typer.Option(
        "--grid", help="PATH=VALUES: a comma list (YAML), linspace(a, b, n), logspace(a, b, n), "
                       "range(start, stop, step), uniform(lo, hi, n), normal(mean, std, n), lognormal(median, sigma, n) "
                       "or truncnormal(mean, std, lo, hi, n). Repeatable: the Cartesian product.")] = None,
    zip_: Annotated[bool, typer.Option("--zip", help="Pair the grids' values instead of their product.")] = False,
    out: Annotated[Optional[Path], typer.Option("--out", help="Output folder (default results/sweeps/<name>/).")] = None,
    workers: Annotated[Optional[int], typer.Option("--workers", help="Local processes (default: all cores).")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the sweep in --out (running again "
                                                          "into the same folder resumes too).")] = False,
    save_traces: Annotated[str, typer.Option("--save-traces", help="HDF5 files of: none, failed or all points.")] = "failed",
    rank_by: Annotated[str, typer.Option("--rank-by", help="Metric that ranks the summary's top rows.")] = "rms_position_error_m",
    scheduler: Annotated[Optional[str], typer.Option(
        "--scheduler", help="tcp://HOST:PORT of a Dask distributed scheduler (needs poledrone[dask]).")] = None,
    batch_size: Annotated[Optional[int], typer.Option("--batch-size", help="Points per worker call (default: auto).")] = None,
    margins: Annotated[bool, typer.Option("--margins", help="Add each design's delay and motor-lag margins (s) "
                                                           "to its row: delay_margin_s, motor_lag_margin_s.")] = False,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Seed of the random axes uniform(...), normal(...), "
                                                               "lognormal(...), truncnormal(...) (default sweep.seed).")] = None,
    set_: SetOpt = None,
) -> None:
    """Sweep config keys over a grid: batched, parallel, resumable; writes metrics.csv (and summary.csv for random axes)."""
    from .sweep.engine import SweepInterrupted, SweepOptions, run_sweep

    options = SweepOptions(grid=tuple(grid or ()), zip=zip_, out=out, workers=workers, resume=resume,
                           save_traces=save_traces, rank_by=rank_by, scheduler=scheduler, batch_size=batch_size,
                           seed=seed, margins=margins)
    _announce_compilation()
    try:
        outcome = run_sweep(_load(config, set_), options=options, warn=lambda line: err(f"warning: {line}"))
    except SweepInterrupted as exc:
        fail(130, str(exc))
    for line in outcome.summary_lines(rank_by=rank_by):
        print(line)


# ---- compare (poledrone.compare) ----
@app.command()
@guarded
def compare(
    base: Annotated[Path, typer.Argument(help="Baseline: a run's metrics JSON or a sweep metrics.csv.", show_default=False)],
    new: Annotated[Path, typer.Argument(help="The table to check against it (same kind).", show_default=False)],
    tolerances: Annotated[Optional[Path], typer.Option(
        "--tolerances", help="YAML of per-metric atol/rtol/direction over the packaged defaults.")] = None,
    markdown: Annotated[Optional[Path], typer.Option("--markdown", help="Also write the markdown report here.")] = None,
    all_rows: Annotated[bool, typer.Option("--all", help="List every compared value, not only the changed ones.")] = False,
) -> None:
    """Compare two metric tables; exit 1 on a regression, 2 on bad input."""
    from .results.compare import compare_files

    result = compare_files(base, new, tolerances=tolerances)
    text = result.markdown(all_rows=all_rows)
    print(text, end="")
    if markdown is not None:
        markdown.parent.mkdir(parents=True, exist_ok=True)
        markdown.write_text(text, encoding="utf-8")
    if result.regressed:
        fail(1, f"error: {len(result.regressions)} regression(s) against {base}")


# ---- plot (poledrone.plot) ----
FormatOpt = Annotated[str, typer.Option("--format", help="Figure format: png, svg or pdf.")]


@app.command()
@guarded
def plot(
    paths: Annotated[list[Path], typer.Argument(
        help="A run file (.h5), a sweep folder holding metrics.csv, or two or more run files with "
             "--compare-observers.", show_default=False)],
    out: Annotated[Optional[Path], typer.Option("--out", help="Output folder (default: beside the run file / "
                                                 "in the sweep folder).")] = None,
    fmt: FormatOpt = "png",
    metric: Annotated[Optional[str], typer.Option("--metric", help="Sweep: the metric to chart.")] = None,
    hist: Annotated[bool, typer.Option("--hist", help="Monte Carlo sweep: histograms of the metrics (--metric: "
                                                      "only that one) with the summary's percentiles.")] = False,
    x: Annotated[Optional[str], typer.Option("--x", help="Sweep: swept key path on the x axis.")] = None,
    y: Annotated[Optional[str], typer.Option("--y", help="Sweep: a second swept key path (heatmap).")] = None,
    compare_observers: Annotated[bool, typer.Option(
        "--compare-observers", help="Overlay the observer estimates of several runs (thesis Figs 5.2-5.5).")] = False,
    labels: Annotated[Optional[list[str]], typer.Option(
        "--label", help="--compare-observers: legend label of each run, in order (repeat; default: its poles).")] = None,
) -> None:
    """Write figures: a run's (one per topic), a sweep chart, or an observer comparison."""
    from .plot.dispatch import plot_paths
    from .plot.figures import PlotError

    try:
        written = plot_paths(paths, out=out, fmt=fmt, metric=metric, hist=hist, x=x, y=y,
                             compare_observers=compare_observers, labels=labels)
    except PlotError as exc:
        fail(2, f"error: {exc}")
    for path in written:
        print(f"wrote {path}")


@app.command("plot-weights")
@guarded
def plot_weights(
    config: ConfigArg,
    out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("results/runs"),
    fmt: FormatOpt = "png",
    set_: SetOpt = None,
) -> None:
    """Bode diagrams of the configured FS-LQR weights (thesis Figs 4.15-4.22), one panel per distinct filter."""
    from .plot.figures import FORMATS
    from .plot.weights import plot_weights as make_plot

    if fmt not in FORMATS:
        fail(2, f"error: --format {fmt}: choose one of {', '.join(FORMATS)}")
    cfg = _load(config, set_)
    if cfg.controller.kind == "lqr":
        err(f"{cfg.name}: plain LQR has no frequency-shaped weights; drawing the constant Q and R diagonals")
    for path in make_plot(cfg, out_dir=out, fmt=fmt):
        print(f"wrote {path}")


def _version(value: bool) -> None:
    if value:
        from . import __version__

        print(f"poledrone {__version__}")
        raise typer.Exit(0)


def _collect_from_here() -> None:
    """Turn the garbage collector on for what follows; what the start-up made stays out of its passes."""
    gc.freeze()
    gc.enable()


# Commands whose in-process work is long or makes figures (reference cycles): they run with the
# garbage collector on.  The others (validate, design, run, compare) are short and allocate mostly
# modules, classes and arrays that live until the process exits.
COLLECTING = frozenset({"sweep", "reproduce", "robustness", "plot", "plot-weights"})


@app.callback()
def _root(
    ctx: typer.Context,
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """poledrone: FS-LQR experiments on a pole-balancing quadcopter (thesis reproduction)."""
    if ctx.invoked_subcommand in COLLECTING:
        _collect_from_here()


def main() -> None:
    """Console entry point.

    The garbage collector is off while a command imports numba, scipy and h5py (about 0.1 s of
    collections over objects that live until exit) and stays off for the short commands; the
    :data:`COLLECTING` ones, and ``run --plot`` for its figures, turn it back on, with what was
    made until then frozen out of its passes.  At exit the objects left are frozen out of the
    collector's last pass: walking numba's and scipy's object graphs once more costs about 0.2 s
    and frees nothing the process does not free anyway.
    """
    import atexit

    from .shell import process_start

    process_start()
    gc.disable()
    atexit.register(gc.freeze)
    app()
