"""Benchmark: whole processes, as a user runs them, against a python-control user's whole script.

Times (wall clock, median of --repeats, after one warm-up run that fills numba's cache and
the OS file cache):

* ``poledrone validate configs/circle.yaml``                      (target <= 0.3 s)
* ``poledrone run configs/circle.yaml --out <tmp>/circle.h5``      (target <= 1.0 s)
* the first run in a fresh environment: ``poledrone run configs/circle.yaml`` with numba's cache
  pointed at a new empty folder each time (``NUMBA_CACHE_DIR``), so it compiles the kernels
  (``--cold`` runs, default 3; target <= 7 s)
* ``python benchmarks/pc_user_circle.py`` -- the same design and closed loop with
  python-control (``control.lqr``, ``control.input_output_response`` on the same output
  times), as interconnected blocks and, with ``--loop one-nlsys``, as one hand-written
  update function; the ratio to ``poledrone run`` is printed (target >= 3x).

Run from the repository root with the project's virtualenv:

    python benchmarks/bench_process.py                   # everything (a few minutes)
    python benchmarks/bench_process.py --skip-interconnect --repeats 3

It also prints the CPU time (user + sys) of each process, which a busy machine inflates
less than the wall clock, and the load average.  See benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def poledrone_cmd() -> list[str]:
    """The console script beside this interpreter (what a user types), else ``python -m poledrone``."""
    script = Path(sys.executable).parent / "poledrone"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "poledrone"]


# An installed package has its bytecode (pip compiles it); a checkout gets it on its first import,
# unless PYTHONDONTWRITEBYTECODE forbids writing it: then every process would compile poledrone's
# source again (~40 ms that no user pays).  The warm-up run writes it.
CHILD_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def timed(cmd: list[str], *, env: dict[str, str] | None = None) -> tuple[float, float, str]:
    """(wall s, CPU s = user + sys of the child and its children, stdout); raises if the command fails."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env or CHILD_ENV)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({out.returncode}): {out.stderr.strip()}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, out.stdout


def measure(label: str, cmd: list[str], *, repeats: int, warm: bool) -> dict:
    if warm:
        timed(cmd)
    walls, cpus, stdout = [], [], ""
    for _ in range(repeats):
        wall, cpu, stdout = timed(cmd)
        walls.append(wall)
        cpus.append(cpu)
    row = {"label": label, "wall": statistics.median(walls), "wall_min": min(walls), "wall_max": max(walls),
           "cpu": statistics.median(cpus), "stdout": stdout}
    print(f"  {label:<52} {row['wall']:7.2f} s  (min {row['wall_min']:.2f}, max {row['wall_max']:.2f}; "
          f"CPU {row['cpu']:.2f} s)", flush=True)
    return row


def measure_cold(label: str, cmd: list[str], *, repeats: int, tmp: Path) -> dict:
    """``cmd`` ``repeats`` times, each with numba's cache in a new empty folder (a fresh environment)."""
    walls, cpus = [], []
    for k in range(repeats):
        cache = tmp / f"numba-cold-{k}"
        wall, cpu, _ = timed(cmd, env={**CHILD_ENV, "NUMBA_CACHE_DIR": str(cache)})
        shutil.rmtree(cache, ignore_errors=True)
        walls.append(wall)
        cpus.append(cpu)
    row = {"label": label, "wall": statistics.median(walls), "wall_min": min(walls), "wall_max": max(walls),
           "cpu": statistics.median(cpus)}
    print(f"  {label:<52} {row['wall']:7.2f} s  (min {row['wall_min']:.2f}, max {row['wall_max']:.2f}; "
          f"CPU {row['cpu']:.2f} s)", flush=True)
    return row


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=5, help="timed runs of each command (default 5; the median is reported)")
    p.add_argument("--skip-interconnect", action="store_true",
                   help="skip the interconnected python-control script (the slow one, ~20 s a run)")
    p.add_argument("--skip-one-nlsys", action="store_true", help="skip the one-nlsys python-control script")
    p.add_argument("--cold", type=int, default=3, help="first runs in a fresh environment to time (default 3; 0 skips)")
    args = p.parse_args(argv)

    import control
    import numba
    import numpy as np
    import scipy

    pd = poledrone_cmd()
    tmp = Path(tempfile.mkdtemp(prefix="bench-process-"))
    try:
        print("whole-process benchmark (warm caches; wall clock, median of "
              f"{args.repeats}; CPU = user + sys of the process)")
        print(f"  machine: {cpu_model()}, {os.cpu_count()} cores; load average at start "
              f"{', '.join(f'{v:.2f}' for v in os.getloadavg())}")
        print(f"  python {sys.version.split()[0]}, numpy {np.__version__}, scipy {scipy.__version__}, "
              f"numba {numba.__version__}, control {control.__version__}")
        print(f"  poledrone: {' '.join(pd)}; bytecode caches on (as installed)")
        print()
        config = "configs/circle.yaml"
        validate = measure(f"poledrone validate {config}", [*pd, "validate", config],
                           repeats=args.repeats, warm=True)
        run = measure(f"poledrone run {config} --out <tmp>/circle.h5",
                      [*pd, "run", config, "--out", str(tmp / "circle.h5"), "--json"], repeats=args.repeats, warm=True)
        pd_rms = json.loads(run["stdout"])["rms_position_error_m"]
        cold = (measure_cold(f"first poledrone run {config} (empty numba cache)",
                             [*pd, "run", config, "--out", str(tmp / "cold.h5")], repeats=args.cold, tmp=tmp)
                if args.cold > 0 else None)
        timed([sys.executable, "-c", "import control"])  # python-control's files in the OS cache too
        pcs = []
        script = str(ROOT / "benchmarks" / "pc_user_circle.py")
        for loop, skip in (("one-nlsys", args.skip_one_nlsys), ("interconnect", args.skip_interconnect)):
            if not skip:
                pcs.append(measure(f"python-control user script, --loop {loop}", [sys.executable, script, "--loop", loop],
                                   repeats=args.repeats, warm=False))
        print()
        ok = True
        print(f"  poledrone validate: {validate['wall']:.2f} s (target <= 0.3 s: {'met' if validate['wall'] <= 0.3 else 'NOT met'})")
        print(f"  poledrone run:      {run['wall']:.2f} s (target <= 1.0 s: {'met' if run['wall'] <= 1.0 else 'NOT met'})")
        if cold is not None:
            print(f"  first run (compiling): {cold['wall']:.2f} s, median of {args.cold} (slowest {cold['wall_max']:.2f} s; "
                  f"target <= 7 s: {'met' if cold['wall'] <= 7.0 else 'NOT met'})")
        for row in pcs:
            res = json.loads(row["stdout"].splitlines()[-1])
            rel = abs(res["rms_position_error_m"] - pd_rms) / pd_rms
            same = res["success"] and rel < 1e-6
            ok &= same
            ratio = row["wall"] / run["wall"]
            print(f"  {row['label']}: {row['wall']:.2f} s = {ratio:.1f}x poledrone run "
                  f"(target >= 3x: {'met' if ratio >= 3 else 'NOT met'}); CPU ratio {row['cpu'] / run['cpu']:.1f}x; "
                  f"rms position error {res['rms_position_error_m']:.9g} m vs poledrone's {pd_rms:.9g} m "
                  f"(rel. diff {rel:.1e}{'' if same else ' -- NOT the same result'})")
        return 0 if ok else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
