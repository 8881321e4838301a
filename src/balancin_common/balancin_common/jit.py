"""``jit``: compile a numeric loop with numba when it is available (no rclpy).

The batch kernels (balancin_kf.batch, balancin_sim.simulation) are plain Python
loops over floats and arrays; numba compiles them (cached on disk, GIL
released) to native code.  Without numba, or with ``BALANCIN_NO_JIT=1``, the
same source runs as Python and gives the same results to rounding.
"""

from __future__ import annotations

import os

try:
    if os.environ.get('BALANCIN_NO_JIT'):
        raise ImportError
    from numba import njit as _njit

    HAVE_JIT = True
except ImportError:  # pragma: no cover - depends on the environment
    _njit = None
    HAVE_JIT = False


def jit(fn):
    """``fn`` compiled by numba (cache, nogil) when HAVE_JIT, else ``fn`` itself."""
    return _njit(cache=True, nogil=True)(fn) if HAVE_JIT else fn


@jit
def _one(x):
    return x + 1.0


def warm() -> None:
    """Set up numba's CPU target now (~0.3 s at a process's first compile or cache load),
    e.g. before forking processes that will load kernels."""
    _one(0.0)
