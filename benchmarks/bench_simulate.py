"""Benchmark: poledrone's numba RK4 against python-control's input_output_response.

Both integrate the same closed loop -- the thesis's FS-LQR on the default 15-s circle
(radius 0.5 m, 3 rad/s, dt = 1 ms): the nonlinear model ``poledrone.model.plant.dynamics``,
the controller ``design.controller_ss()`` (same gains), the error system on the position
reference, the hover feed-forward, the same initial state.  Both are compared with a tight
reference (scipy ``solve_ivp`` DOP853, rtol 1e-10, atol 1e-12) of
``poledrone.sim.simulate.closed_loop_derivative`` on the logged time grid.

Run from the repository root:

    python benchmarks/bench_simulate.py            # numba's on-disk cache as usual
    python benchmarks/bench_simulate.py --cold     # empty numba cache: real compile time

See benchmarks/README.md for what it prints.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=None, help="simulated time, s (default: the config's 15 s)")
    p.add_argument("--repeats", type=int, default=5, help="timed poledrone runs after the warm-up (default 5)")
    p.add_argument("--cold", action="store_true",
                   help="point NUMBA_CACHE_DIR at an empty temporary directory, so the warm-up really compiles")
    p.add_argument("--tight-rtol", type=float, default=1e-7,
                   help="rtol of the extra python-control runs meant to match poledrone's accuracy "
                        "(atol = 1e-3 rtol; default 1e-7)")
    p.add_argument("--skip-tight", action="store_true", help="skip the (slow) tight-tolerance python-control runs")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    cache_dir = None
    if args.cold:
        if "numba" in sys.modules:
            raise SystemExit("--cold must be set before numba is imported")
        cache_dir = tempfile.mkdtemp(prefix="poledrone-numba-cache-")
        os.environ["NUMBA_CACHE_DIR"] = cache_dir
    try:
        return run(args, cache_dir)
    finally:
        if cache_dir:
            shutil.rmtree(cache_dir, ignore_errors=True)


def run(args, cache_dir) -> int:
    import control
    import numba
    import numpy as np
    import scipy
    from scipy.integrate import solve_ivp

    import poledrone.sim.simulate as psim
    from poledrone.sim import kernel
    from poledrone.model.names import INPUT_NAMES, STATE_NAMES
    from poledrone.control.design import design
    from poledrone.config.loader import config_from_dict
    from poledrone.model.names import IDX
    from poledrone.model.plant import dynamics
    from poledrone.sim.references import reference_positions

    data = {} if args.duration is None else {"simulation": {"duration": args.duration}}
    config = config_from_dict(data)
    dsg = design(config)
    m = psim.loop_matrices(config, dsg)
    if m.noise.channels.size or m.n_obs or m.use_obs:
        raise SystemExit("the benchmark config must be noise-free state feedback without observer")
    sim, ref_cfg = config.simulation, config.reference
    T = np.arange(sim.n_steps + 1) * sim.dt
    z16 = np.zeros(16)
    pos = [IDX[s] for s in ("x", "y", "z")]
    pole = [IDX[s] for s in ("a", "b")]

    def ref_at(t):
        return reference_positions(ref_cfg, np.array([t]))[0]

    print("poledrone simulation benchmark")
    print(f"  python {sys.version.split()[0]}, numpy {np.__version__}, scipy {scipy.__version__}, "
          f"numba {numba.__version__}, control {control.__version__}")
    print(f"  case: {dsg.kind} on a {ref_cfg.kind} (radius {getattr(ref_cfg, 'radius', '-')} m, "
          f"omega {getattr(ref_cfg, 'omega', '-')} rad/s), {sim.duration:g} s, dt {sim.dt:g} s, "
          f"{T.size} logged points, {m.x0.size} closed-loop states "
          f"(16 plant + {m.Ac.shape[0]} controller)")
    print()

    # ------------------------------------------------------------------ poledrone
    t0 = time.perf_counter()
    first = psim.simulate(config, dsg)
    t_first = time.perf_counter() - t0
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        res = psim.simulate(config, dsg)
        times.append(time.perf_counter() - t0)
    t_pd, t_pd_med = min(times), statistics.median(times)
    assert res.status == "completed", res.message
    assert np.array_equal(res.states, first.states), "repeat runs differ"
    compiled = (kernel.integrate, kernel.derivative)
    hits = sum(sum(f.stats.cache_hits.values()) for f in compiled)
    misses = sum(sum(f.stats.cache_misses.values()) for f in compiled)
    origin = ("compiled from scratch (--cold, empty cache)" if cache_dir else
              f"numba cache {kernel.integrate.stats.cache_path}: {hits} hit(s), {misses} miss(es)")
    print("poledrone (simulate(config, design): loop assembly, stability check, numba RK4, result arrays)")
    print(f"  first call (warm-up, excluded): {t_first:.3f} s -> compile/cache-load overhead "
          f"~{t_first - t_pd_med:.3f} s; {origin}")
    print(f"  timed runs: {args.repeats}, min {t_pd:.4f} s, median {t_pd_med:.4f} s; "
          f"substeps {res.substeps}, fastest mode {res.fastest_mode:.4g} rad/s, status {res.status}")
    print()

    # ------------------------------------------------------------------ tight reference
    nfev_ref = [0]

    def f_ref(t, X):
        nfev_ref[0] += 1
        return psim.closed_loop_derivative(m, X, ref=ref_at(t), noise16=z16)

    t0 = time.perf_counter()
    sol = solve_ivp(f_ref, (T[0], T[-1]), m.x0, method="DOP853", t_eval=T, rtol=1e-10, atol=1e-12)
    t_ref = time.perf_counter() - t0
    if not sol.success:
        raise SystemExit(f"reference solver failed: {sol.message}")
    X_ref = sol.y.T
    print(f"reference: solve_ivp DOP853 rtol 1e-10 atol 1e-12 on closed_loop_derivative: "
          f"{t_ref:.2f} s, {nfev_ref[0]} f-evals")
    print()

    def errors(states16):
        return (float(np.max(np.abs(states16[:, pos] - X_ref[:, pos]))),
                float(np.max(np.abs(states16[:, pole] - X_ref[:, pole]))))

    # ------------------------------------------------------------------ python-control systems
    Ac, Bc, Cc, Dc = dsg.controller_ss()
    counter = [0]

    def plant_upd(t, x, u, params):
        counter[0] += 1
        return dynamics(x, u, config.plant.params())

    plant = control.nlsys(plant_upd, lambda t, x, u, params: x, states=[f"p_{s}" for s in STATE_NAMES],
                          inputs=list(INPUT_NAMES), outputs=list(STATE_NAMES), name="plant")
    reference = control.nlsys(None, lambda t, x, u, params: ref_at(t), inputs=0,
                              outputs=["x_ref", "y_ref", "z_ref"], name="reference")
    S = np.zeros((16, 3))
    S[IDX["x"], 0] = S[IDX["y"], 1] = S[IDX["z"], 2] = 1.0
    e_names = [f"e_{s}" for s in STATE_NAMES]
    du_names = [f"du_{u}" for u in INPUT_NAMES]
    error = control.ss(np.zeros((0, 0)), np.zeros((0, 19)), np.zeros((16, 0)), np.hstack([np.eye(16), -S]),
                       inputs=list(STATE_NAMES) + ["x_ref", "y_ref", "z_ref"], outputs=e_names, name="error")
    ctrl = control.ss(Ac, Bc, Cc, Dc, inputs=e_names, outputs=du_names,
                      states=list(dsg.controller_states), name="controller")
    ustar = m.ustar.copy()
    feedforward = control.nlsys(None, lambda t, x, u, params: ustar + u, inputs=du_names,
                                outputs=list(INPUT_NAMES), name="feedforward")
    loop = control.interconnect([plant, reference, error, ctrl, feedforward], inplist=[],
                                outlist=list(STATE_NAMES), name="closed_loop")
    labels = list(loop.state_labels)
    expected = [f"plant_p_{s}" for s in STATE_NAMES] + [f"controller_{s}" for s in dsg.controller_states]
    if labels != expected:
        raise SystemExit(f"unexpected state order of the interconnection: {labels}")

    def mono_upd(t, x, u, params):
        counter[0] += 1
        return psim.closed_loop_derivative(m, x, ref=ref_at(t), noise16=z16)

    mono = control.nlsys(mono_upd, lambda t, x, u, params: x[:16], states=m.x0.size, inputs=0, outputs=16,
                         name="closed_loop_derivative")

    # the interconnection is the same loop: compare right-hand sides at random states and times
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(20):
        X = m.x0 + 0.1 * rng.standard_normal(m.x0.size)
        t = float(rng.uniform(T[0], T[-1]))
        a = loop._rhs(t, X, np.zeros(0))
        b = psim.closed_loop_derivative(m, X, ref=ref_at(t), noise16=z16)
        worst = max(worst, float(np.max(np.abs(a - b)) / np.max(np.abs(b))))
    print("python-control closed loop: interconnect(plant nlsys [poledrone.model.plant.dynamics], reference nlsys,")
    print("  error ss, controller ss [design.controller_ss()], hover feed-forward nlsys)")
    print(f"  its right-hand side vs closed_loop_derivative at 20 random states: max rel. diff {worst:.1e}")
    print()

    runs = []  # (label, wall, pos_err, pole_err, nfev)
    e_pd = errors(res.states)
    runs.append(("poledrone simulate (RK4 dt 1 ms, numba), min of repeats", t_pd, *e_pd, None))

    def pc(label, sys_, **kw):
        counter[0] = 0
        t0 = time.perf_counter()
        r = control.input_output_response(sys_, timepts=T, initial_state=m.x0, t_eval=T, return_states=True, **kw)
        wall = time.perf_counter() - t0
        nfev = counter[0]
        if not r.success:
            print(f"  {label}: solver failed: {r.message}")
        runs.append((label, wall, *errors(np.asarray(r.states).T[:, :16]), nfev))
        print(f"  done: {label} ({wall:.2f} s)", flush=True)

    print("python-control runs (one each; progress):")
    pc("pc interconnect, defaults (RK45 rtol 1e-3 atol 1e-6)", loop)
    pc("pc interconnect, solve_ivp_method='RK45' (its defaults)", loop, solve_ivp_method="RK45")
    pc("pc closed_loop_derivative nlsys, defaults", mono)
    if not args.skip_tight:
        rt = args.tight_rtol
        tight = {"rtol": rt, "atol": rt * 1e-3}
        pc(f"pc interconnect, RK45 rtol {rt:g} atol {rt * 1e-3:g}", loop, solve_ivp_method="RK45",
           solve_ivp_kwargs=tight)
        pc(f"pc closed_loop_derivative nlsys, RK45 rtol {rt:g} atol {rt * 1e-3:g}", mono,
           solve_ivp_method="RK45", solve_ivp_kwargs=tight)
    print()

    # ------------------------------------------------------------------ table
    w = max(len(r[0]) for r in runs)
    print(f"{'run':<{w}}  {'wall s':>8}  {'pc/pd':>7}  {'max|x,y,z err| m':>16}  {'max|a,b err| m':>14}  {'f-evals':>8}")
    for label, wall, ep, eb, nfev in runs:
        print(f"{label:<{w}}  {wall:>8.3f}  {wall / t_pd:>7.1f}  {ep:>16.2e}  {eb:>14.2e}  "
              f"{'-' if nfev is None else nfev:>8}")
    print("  (pc/pd = wall time / poledrone's min wall time; f-evals = right-hand-side evaluations;")
    print("   python-control's wall time includes its pass over t_eval evaluating the outputs)")
    print()

    as_good = [r for r in runs[1:] if r[2] <= e_pd[0]]
    if as_good:
        best = min(as_good, key=lambda r: r[1])
        ratio = best[1] / t_pd
        verdict = "meets" if ratio >= 3 else "MISSES"
        print(f"fastest python-control run with position error <= poledrone's ({e_pd[0]:.2e} m): "
              f"{best[0]}: {best[1]:.3f} s, {ratio:.1f}x poledrone's time ({verdict} the >= 3x target)")
    else:
        print(f"no python-control run reached poledrone's position error ({e_pd[0]:.2e} m)")
    fastest = min(runs[1:], key=lambda r: r[1])
    print(f"fastest python-control run at any accuracy: {fastest[0]}: {fastest[1]:.3f} s, "
          f"{fastest[1] / t_pd:.1f}x poledrone's time, position error {fastest[2]:.2e} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
