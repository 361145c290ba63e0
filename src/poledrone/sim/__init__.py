"""Simulation: references, noise schedules and the compiled closed-loop RK4.

Importing this package first makes sure numba can cache the kernels (a user cache
folder when the installed package is read-only), before any module here imports numba.
"""

from .numba_cache import use_writable_cache

use_writable_cache()
