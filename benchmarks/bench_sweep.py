"""Benchmark: a poledrone sweep against sequential python-control runs of the same loops.

The sweep: the thesis's FS-LQR on the default 15-s circle (radius 0.5 m, 3 rad/s,
dt = 1 ms), ``--points`` designs (default 256) with the x and y resonator gains zipped over
``linspace(300, 700, N)``; every point is a different design.  It is timed end to end,
as ``poledrone sweep`` runs it: expanding and validating the grid, the process pool
(``--workers``, default all cores), designing every point, the batched numba RK4, the
metrics and the appended table.  numba's kernels are loaded once before the clock starts
(printed separately), as any second command would find them in the on-disk cache.

The reference: python-control's ``input_output_response`` (its defaults: RK45, rtol 1e-3,
atol 1e-6) on the same closed loop of the first ``--reference-runs`` points, one after the
other.  The loop is an ``nlsys`` whose update function is poledrone's numba-compiled
``simulate.closed_loop_derivative`` -- python-control at its cheapest per evaluation (an
interconnection of python-control blocks around the pure-Python plant is several times
slower, see bench_simulate.py).  256 such runs would take a quarter of an hour, so only
``--reference-runs`` are run and the time of 256 is **extrapolated linearly** (mean time per
run x number of points); the script says so.  Design time is not counted for the
reference runs (only the integrations), so the ratio is conservative.  An untimed short run
first loads what a first call loads once (the compiled derivative, the solver's code), so every
timed run is a steady one.

Run from the repository root:

    python benchmarks/bench_sweep.py                  # 256 points, 4 reference runs
    python benchmarks/bench_sweep.py --reference-runs 8 --workers 2
    python benchmarks/bench_sweep.py --monte-carlo     # 1000 masses, one design (target >= 300x)
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

TARGET = 150.0          # every point its own design (issue: sweeps >= 150x python-control per run)
TARGET_MONTE_CARLO = 300.0  # one design, the flown mass varied (Monte Carlo >= 300x)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--points", type=int, default=None, help="sweep points (default 256; 1000 with --monte-carlo)")
    p.add_argument("--monte-carlo", action="store_true",
                   help="one design (design_plant pinned at 0.5 kg), plant.mass = uniform(0.4, 0.6, N) seeded")
    p.add_argument("--reference-runs", type=int, default=4,
                   help="python-control runs actually timed; the rest is extrapolated (default 4)")
    p.add_argument("--workers", type=int, default=None, help="sweep processes (default: all cores)")
    p.add_argument("--duration", type=float, default=None, help="simulated time, s (default: the config's 15 s)")
    p.add_argument("--out", type=Path, default=None, help="sweep folder (default: a temporary one, deleted)")
    return p.parse_args(argv)


class _Quiet:
    """Progress every 10 % on stderr, so a long run shows it is alive."""

    def start(self, *, name, total, skipped):
        self.total, self.n, self.next = total, 0, max(1, total // 10)

    def done(self, rows):
        self.n += len(rows)
        if self.n >= self.next or self.n == self.total:
            print(f"  sweep: {self.n}/{self.total} points", file=sys.stderr, flush=True)
            self.next = self.n + max(1, self.total // 10)

    def stop(self):
        pass


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.out is None:
        with tempfile.TemporaryDirectory(prefix="poledrone-bench-sweep-") as tmp:
            return run(args, Path(tmp) / "sweep")
    return run(args, args.out)


def run(args, out: Path) -> int:
    import control
    import numba
    import numpy as np
    import scipy

    from poledrone.sweep.batch import warm
    from poledrone.control.design import design
    from poledrone.config.loader import config_from_dict
    from poledrone.model.names import IDX
    from poledrone.sim.references import reference_positions
    from poledrone.sweep.runners import default_workers
    from poledrone.sim.simulate import closed_loop_derivative, loop_matrices
    from poledrone.sweep.engine import SweepOptions, plan_sweep, run_sweep

    data = {"name": "bench_sweep"}
    if args.duration is not None:
        data["simulation"] = {"duration": args.duration}
    n = args.points or (1000 if args.monte_carlo else 256)
    if args.monte_carlo:
        data["design_plant"] = {"mass": 0.5}  # one design for every point: only the flown plant varies
    config = config_from_dict(data)
    if args.monte_carlo:
        gains = f"uniform(0.4, 0.6, {n})"
        grid = (f"plant.mass={gains}",)
        target = TARGET_MONTE_CARLO
    else:
        gains = f"linspace(300, 700, {n})"
        grid = (f"controller.state_weights.x.resonator.gain={gains}", f"controller.state_weights.y.resonator.gain={gains}")
        target = TARGET
    sim = config.simulation
    workers = args.workers or default_workers()
    print("poledrone sweep benchmark")
    print(f"  python {sys.version.split()[0]}, numpy {np.__version__}, scipy {scipy.__version__}, "
          f"numba {numba.__version__}, control {control.__version__}; {default_workers()} cores available")
    what = (f"one design, the flown mass drawn from {gains} (seed 0)" if args.monte_carlo
            else f"x and y resonator gains zipped over {gains}")
    print(f"  case: FS-LQR on the {config.reference.kind}, {sim.duration:g} s at dt {sim.dt:g} s; {n} points: {what}")
    print()

    t0 = time.perf_counter()
    warm()
    print(f"numba kernels loaded (or compiled) before timing: {time.perf_counter() - t0:.2f} s")

    # ------------------------------------------------------------------ python-control reference, set-up
    plan = plan_sweep(config, grid=grid, zip_=True, seed=0)
    if args.monte_carlo:  # the case's premise: every point flies the one design
        designed_on = {p.config.model_plant.mass for p in plan.points[:args.reference_runs + 1]}
        if designed_on != {0.5}:
            raise SystemExit(f"Monte Carlo points are designed on masses {designed_on}, expected the pinned 0.5 kg")
    T = np.arange(sim.n_steps + 1) * sim.dt
    z16 = np.zeros(16)
    pos = [IDX["x"], IDX["y"], IDX["z"]]
    window = T >= sim.window_start - 1e-12
    k = max(1, min(args.reference_runs, n))

    def reference_run(cfg, timepts):
        """python-control's run of the point's loop over ``timepts``: (wall time s, response)."""
        m = loop_matrices(cfg, design(cfg))

        def update(t, x, u, params, m=m, ref_cfg=cfg.reference):
            return closed_loop_derivative(m, x, ref=reference_positions(ref_cfg, np.array([t]))[0], noise16=z16)

        loop = control.nlsys(update, lambda t, x, u, params: x[:16], states=m.x0.size, inputs=0, outputs=16,
                             name="closed_loop")
        t0 = time.perf_counter()
        resp = control.input_output_response(loop, timepts=timepts, initial_state=m.x0, t_eval=timepts)
        return time.perf_counter() - t0, resp

    # untimed: the first call loads the compiled derivative and python-control's solver path, a
    # one-time cost (one to a few seconds here) that would otherwise inflate the first timed run
    warm_up, _ = reference_run(plan.points[0].config, T[:101])
    before = [(point, *reference_run(point.config, T)) for point in plan.points[:k // 2]]

    # ------------------------------------------------------------------ poledrone sweep
    t0 = time.perf_counter()
    outcome = run_sweep(config, options=SweepOptions(grid=grid, zip=True, out=out, workers=workers, save_traces="none",
                                                     seed=0),
                        reporter=_Quiet())
    t_sweep = time.perf_counter() - t0
    counts = outcome.counts()
    if outcome.ran != n:
        raise SystemExit(f"the sweep ran {outcome.ran} points, expected {n} (is {out} a leftover folder?)")
    print(f"poledrone sweep: {n} points, {workers} workers, {t_sweep:.2f} s end to end "
          f"({n / t_sweep:.1f} points/s); status {counts}")
    print()

    # ------------------------------------------------------------------ python-control reference, the rest
    after = [(point, *reference_run(point.config, T)) for point in plan.points[k // 2:k]]
    rows = {r["id"]: r for r in outcome.rows}
    walls, diffs = [], []
    print(f"python-control input_output_response (defaults: RK45 rtol 1e-3 atol 1e-6) on the first {k} points "
          f"(after an untimed {T[100]:g}-s warm-up run, {warm_up:.2f} s; {len(before)} timed just before the sweep, "
          f"{len(after)} just after it):")
    for point, wall, resp in before + after:
        cfg = point.config
        walls.append(wall)
        states = np.asarray(resp.states).T
        err = np.linalg.norm(states[window][:, pos] - reference_positions(cfg.reference, T[window]), axis=1)
        rms = float(np.sqrt(np.mean(err**2)))
        swept = float(rows[point.id]["rms_position_error_m"])
        diffs.append(abs(rms - swept) / swept)
        print(f"  point {point.id} ({point.label()}): {walls[-1]:.2f} s; rms position error "
              f"{rms:.6g} m vs the sweep's {swept:.6g} m (rel. diff {diffs[-1]:.1e})", flush=True)
    if before and after:
        print(f"  mean before the sweep {statistics.fmean(w for _, w, _ in before):.2f} s, "
              f"after it {statistics.fmean(w for _, w, _ in after):.2f} s")
    mean = statistics.fmean(walls)
    t_ref = mean * n
    ratio = t_ref / t_sweep
    print()
    print(f"reference: {k} runs timed (mean {mean:.2f} s, min {min(walls):.2f} s, max {max(walls):.2f} s); "
          f"{n} sequential runs EXTRAPOLATED linearly: {mean:.2f} s x {n} = {t_ref:.0f} s")
    print(f"speed-up: {t_ref:.0f} s / {t_sweep:.2f} s = {ratio:.1f}x "
          f"({'meets' if ratio >= target else 'MISSES'} the >= {target:g}x target; extrapolated from {k} runs)")
    per_core = t_sweep * workers / n
    print(f"per run and core: {per_core * 1e3:.1f} ms")
    print(f"the two integrators agree on the rms position error to {max(diffs):.1e} (relative, worst of {k})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
