"""Benchmark: a sweep's memory stays bounded as its points grow (rows streamed, no traces kept).

Runs ``--points`` (default 10 000) short points (the circle, ``--duration`` 1 s at dt = 1 ms,
the flown mass drawn uniformly, one design) with ``--workers`` processes and
``--save-traces none``, and reports the peak resident memory (RSS) of the sweep's own
process and of its largest worker (``resource.getrusage``: RUSAGE_SELF and RUSAGE_CHILDREN,
the latter the largest child reaped) and the CPU time of that process and of all its workers
(which a loaded machine inflates less than the wall clock), beside the same sweep at a tenth
of the points, and the ratio of the two.  Run it with the kernels already compiled (any
earlier run): a first run compiles them, which alone takes more memory than the sweep.

    python benchmarks/bench_memory.py                  # 10 000 points, about a minute on 2 cores
    python benchmarks/bench_memory.py --points 2000
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time

CHILD = r"""
import json, resource, sys, time
from poledrone.config.loader import config_from_dict
from poledrone.sweep.engine import SweepOptions, run_sweep

class Quiet:
    def start(self, **k): pass
    def done(self, rows): pass
    def stop(self): pass

points, duration, workers, out = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
config = config_from_dict({"name": "bench_memory", "design_plant": {"mass": 0.5},
                           "simulation": {"duration": duration}})
t0 = time.perf_counter()
outcome = run_sweep(config, options=SweepOptions(grid=(f"plant.mass=uniform(0.45, 0.55, {points})",), out=out,
                                                 workers=workers, save_traces="none"), reporter=Quiet())
me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"points": len(outcome.rows), "seconds": time.perf_counter() - t0,
                  "self_mb": me.ru_maxrss / 1024, "worker_mb": kids.ru_maxrss / 1024,
                  "self_cpu": me.ru_utime + me.ru_stime, "workers_cpu": kids.ru_utime + kids.ru_stime}))
"""


def measure(points: int, duration: float, workers: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="poledrone-bench-memory-") as tmp:
        out = subprocess.run([sys.executable, "-c", CHILD, str(points), str(duration), str(workers), tmp + "/s"],
                             check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--points", type=int, default=10_000)
    p.add_argument("--duration", type=float, default=1.0, help="simulated s per point (default 1)")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    print(f"sweep memory: circle {args.duration:g} s at dt 1 ms per point, one design, {args.workers} workers, "
          "no traces")
    measured = []
    for n in (args.points // 10, args.points):
        t0 = time.perf_counter()
        m = measure(n, args.duration, args.workers)
        measured.append(m)
        print(f"  {m['points']:>6} points in {m['seconds']:.1f} s: peak RSS sweep process {m['self_mb']:.0f} MB, "
              f"largest worker {m['worker_mb']:.0f} MB ({time.perf_counter() - t0:.0f} s with start-up; CPU "
              f"{m['self_cpu']:.1f} s sweep process, {m['workers_cpu']:.1f} s workers)", flush=True)
    small, large = measured
    print(f"  {large['points']} / {small['points']} points: peak RSS x{large['self_mb'] / small['self_mb']:.2f} "
          f"(sweep process), x{large['worker_mb'] / small['worker_mb']:.2f} (largest worker); bounded means about x1")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
