"""Benchmark: what the reality effects cost per run (target: at most 1.5x the ideal loop).

The thesis circle (configs/circle.yaml, 15 s at dt = 1 ms) flown

- ideal: continuous controller, ideal actuators (the thesis's set-up);
- real: Hummingbird rotors (saturation, 5 ms lag: four more integrated states), a 1 kHz
  sampled controller (exact ZOH filters, held command), 1 ms of latency, 0.5 N of wind: the
  effects on at values the thesis design still flies (a run that stops early would be cheaper,
  so the script refuses a ratio unless both complete).

Each is simulated ``--repeats`` times in one process after a warm-up (numba loaded), as a batch
of ``--batch`` identical runs (a sweep's batch), and the minimum per-run time is reported.

    python benchmarks/bench_reality.py
"""

from __future__ import annotations

import argparse
import time

TARGET = 1.5
REAL = (
    "actuators={kind: rotors, time_constant: 0.005}",
    "controller.sample_time=0.001",
    "controller.delay=0.001",
    "disturbances.wind.force=[0.5, 0.0, 0.0]",
)


def per_run(config, *, batch: int, repeats: int) -> tuple[float, str]:
    from poledrone.control.design import design
    from poledrone.sim.simulate import prepare, simulate_prepared

    run = prepare(config, design(config))
    simulate_prepared([run])  # warm
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        results = simulate_prepared([run] * batch)
        best = min(best, (time.perf_counter() - t0) / batch)
    return best, results[0].status


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    from poledrone.config.loader import load_config

    base = load_config("configs/circle.yaml")
    real = load_config("configs/circle.yaml", overrides=REAL)
    t_ideal, s_ideal = per_run(base, batch=args.batch, repeats=args.repeats)
    t_real, s_real = per_run(real, batch=args.batch, repeats=args.repeats)
    if (s_ideal, s_real) != ("completed", "completed"):
        raise SystemExit(f"a run did not complete (ideal: {s_ideal}, real: {s_real}): no fair ratio")
    ratio = t_real / t_ideal
    print("reality cost per run (15-s circle, dt 1 ms, min of repeats, batches of "
          f"{args.batch}):")
    print(f"  ideal: {t_ideal * 1e3:.1f} ms ({s_ideal})")
    print(f"  real ({'; '.join(REAL)}): {t_real * 1e3:.1f} ms ({s_real})")
    print(f"  ratio {ratio:.2f}x ({'meets' if ratio <= TARGET else 'MISSES'} the <= {TARGET}x target)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
