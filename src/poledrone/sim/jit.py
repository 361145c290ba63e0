"""How poledrone's kernels are compiled: numba's options for them, and the compile listeners.

Every compiled function of :mod:`poledrone.sim` is built with one of these option sets
(``cache=True``: compiled once into numba's on-disk cache; ``error_model="numpy"``: a blown-up
state gives inf/nan and then the status ``DIVERGED``, never an exception).  Importing this module
installs the two ``numba:compile`` listeners, in this order: a cold integrator compiles in two
processes (:mod:`poledrone.sim.two_cores`), and the kernels compile at LLVM -O2
(:mod:`poledrone.sim.opt_level`); the two-core listener is registered first, so the compilations
it starts are outermost ones for the level.
"""

from __future__ import annotations

import numba

from . import opt_level, two_cores

JIT = dict(cache=True, error_model="numpy")
TWO_CORES = two_cores.install()
OPT_LEVEL = opt_level.install()
# The blocks allocate nothing, so they are compiled without numba's reference counting of
# arrays (``_nrt=False``): every array argument of a call would otherwise be counted on entry
# and exit with atomic operations, which cost more than a block's arithmetic for a single run.
BLOCK = dict(JIT, _nrt=False)
LEAF = dict(BLOCK, inline="always")  # blocks inside an evaluation: inlined, compiled once as part of it
# Lane loops run over unsigned indices, ``range(U(b0), U(b1))``: a signed index may be negative
# (numpy's wraparound), which keeps the compiler from vectorizing the loop; an unsigned one gives
# contiguous SIMD loads and stores across the lanes.
U = numba.uint64
