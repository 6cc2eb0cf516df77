"""The one place numba is configured: :func:`kernel` compiles the planner's
inner loops.

Every kernel is compiled with the same options, chosen for reproducibility:

* ``cache=True``: the machine code is written beside the module in
  ``__pycache__`` (git-ignored) and reused by later processes, so only the
  first import on a fresh clone pays the compile (about a second per kernel);
  worker processes load it.
* ``fastmath=False``: IEEE arithmetic, no reassociation, so a kernel gives the
  same bits on every run and in every process. The kernels' sums run in loop
  order, not numpy's pairwise order, and numba's ``exp``/``log`` are libm's,
  not numpy's SIMD ones; so a kernel agrees with the numpy expression it
  replaces to rounding (the tests check about 1e-12 relative), not bit for
  bit. That is why adopting the kernels bumped :data:`sfo_repro.SIM_VERSION`.
* ``error_model="numpy"``: division by zero gives inf / NaN as numpy does,
  instead of raising.
* ``nogil=True``; no ``parallel``: trials already run one per worker process,
  and a kernel's threads would compete with the other worker.

Set ``NUMBA_DISABLE_JIT=1`` to run the kernels as plain Python (slow; useful
with a debugger).
"""

from __future__ import annotations

import numba

__all__ = ["kernel"]


def kernel(fn=None, /):
    """Decorate a function as a compiled kernel (see the module docstring).
    Use as ``@kernel``."""
    options = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")
    if fn is None:
        return numba.njit(**options)
    return numba.njit(**options)(fn)
