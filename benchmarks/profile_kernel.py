"""Profiling aid: a Monte Carlo batch of the compiled kernel, to run under a profiler.

One design (design plant 0.5 kg) flown on ``--lanes`` masses from 0.4 to 0.6 kg, the circle for
``--steps`` steps of dt = 1 ms (default 15 s), integrated as one batch ``--repeats`` times after an
untimed warm-up; prints the minimum kernel time per lane.  It is the batch the README's Speed
section profiles:

    # where the time goes, by timer sampling (works without hardware counters)
    perf record -e cpu-clock -F 5000 -o perf.data python benchmarks/profile_kernel.py --dump-code code.bin
    perf report -i perf.data --sort dso,sym --stdio
    objdump -D -b binary -m i386:x86-64 --adjust-vma=ADDR code.bin   # ADDR: printed by --dump-code

    # instructions, the same on a busy host as on a quiet one: the difference of --repeats 1 and 0
    OPENBLAS_NUM_THREADS=1 valgrind --tool=callgrind --callgrind-out-file=/dev/null \\
        python benchmarks/profile_kernel.py --steps 3000 --repeats 1

Under valgrind numba sees another CPU and compiles the kernels again (minutes, once per cache
folder); give it a cache folder of its own (``NUMBA_CACHE_DIR``) and run it once before the two
counted runs, or the first of them counts the compilation.  ``perf report`` shows the
compiled code as ``[JIT]`` addresses; ``--dump-code`` writes the machine code of the memory mapping
that holds the compiled integrator, and its start address, so the sampled addresses can be matched
to the disassembly.
"""

from __future__ import annotations

import argparse
import ctypes
import time
from pathlib import Path


def mapping_of(address: int) -> tuple[int, int]:
    """(start, end) of this process's memory mapping that contains ``address`` (Linux)."""
    for line in Path("/proc/self/maps").read_text().splitlines():
        lo, hi = (int(v, 16) for v in line.split()[0].split("-"))
        if lo <= address < hi:
            return lo, hi
    raise SystemExit(f"no memory mapping holds {address:#x}")


def count(minimum: int):
    """An argparse type: an integer of at least ``minimum``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum} (got {value})")
        return value
    return parse


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--lanes", type=count(1), default=32, help="runs in the batch (default 32, a sweep's batch)")
    p.add_argument("--steps", type=count(1), default=15000, help="logged steps of the default dt, 1 ms (default 15000: the 15-s circle)")
    p.add_argument("--repeats", type=count(0), default=5, help="timed integrations after the warm-up (default 5)")
    p.add_argument("--dump-code", type=Path, default=None,
                   help="write the machine code of the mapping that holds the compiled integrator here")
    args = p.parse_args(argv)
    from poledrone.config.errors import ConfigError
    from poledrone.config.loader import config_from_dict
    from poledrone.config.simulation import SimulationConfig
    from poledrone.control.design import design
    from poledrone.sim import kernel
    from poledrone.sim.simulate import prepare, simulate_prepared

    dt = SimulationConfig().dt  # the config's default step
    try:
        base = config_from_dict({"name": "profile", "design_plant": {"mass": 0.5},
                                 "simulation": {"duration": args.steps * dt}})
    except ConfigError as exc:  # e.g. fewer steps than a run needs
        p.error(f"--steps {args.steps}: {exc.problems[0]}")
    shared = design(base)
    runs = []
    for i in range(args.lanes):
        d = base.model_dump(mode="json")
        d["plant"]["mass"] = 0.4 + 0.2 * i / max(args.lanes - 1, 1)
        runs.append(prepare(config_from_dict(d), shared))
    results = simulate_prepared(runs)  # warm-up: loads (or compiles) the kernels
    best = float("inf")
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        results = simulate_prepared(runs)
        best = min(best, (time.perf_counter() - t0) / args.lanes)
    statuses = sorted({r.status for r in results})
    if args.repeats:
        print(f"{args.lanes} lanes x {args.steps} steps: {best * 1e3:.2f} ms per lane (min of {args.repeats}); "
              f"status {', '.join(statuses)}")
    if args.dump_code is not None:
        cres = next(iter(kernel.integrate.overloads.values()))
        entry = cres.library.get_pointer_to_function(cres.fndesc.mangled_name)
        lo, hi = mapping_of(entry)
        args.dump_code.write_bytes(ctypes.string_at(lo, hi - lo))
        print(f"integrator at {entry:#x}; wrote {hi - lo} bytes from {lo:#x} to {args.dump_code} "
              f"(objdump ... --adjust-vma={lo:#x})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
