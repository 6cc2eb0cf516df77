"""The one place numba is configured: :func:`kernel` compiles the planner's
inner loops.

Every kernel is compiled with the same options, chosen for reproducibility:

* ``cache=True``: the machine code is written beside the module in
  ``__pycache__`` (git-ignored) and reused by later processes, so only the
  first import on a fresh clone pays the compile (about a second per kernel);
  worker processes load it.
* ``fastmath=False``: IEEE arithmetic, no reassociation and no fused
  multiply-add, so a kernel gives the same bits on every run and in every
  process, and the same bits as the numpy expression it replaces when it
  performs the same operations in the same order. The planner's kernels are
  written that way and are bit-identical to the numpy code they replaced
  (kept in ``tests/reference_*.py`` as the specification): sums along a
  contiguous axis use numpy's pairwise order (:func:`pairwise_sum`), and
  what numba cannot reproduce bit for bit stays a numpy call: ``exp``,
  ``log``, ``arccos``, ``arctan2`` (numpy's SIMD versions differ from libm's
  in the last bit) and matrix products (OpenBLAS). So adopting the kernels
  left every attempt log, and :data:`sfo_repro.SIM_VERSION`, unchanged.
* ``error_model="numpy"``: division by zero gives inf / NaN as numpy does,
  instead of raising.
* ``nogil=True``; no ``parallel``: trials already run one per worker process,
  and a kernel's threads would compete with the other worker.

Set ``NUMBA_DISABLE_JIT=1`` to run the kernels as plain Python (slow; useful
with a debugger).
"""

from __future__ import annotations

import numba

__all__ = ["kernel", "pairwise_sum"]


def kernel(fn=None, /):
    """Decorate a function as a compiled kernel (see the module docstring).
    Use as ``@kernel``."""
    options = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")
    if fn is None:
        return numba.njit(**options)
    return numba.njit(**options)(fn)


@kernel
def pairwise_sum(a, b, n):
    """``sum(a[k] * b[k] for k < n)`` in numpy's pairwise order
    (``numpy/_core/src/umath/loops_utils.h.src``: eight accumulators up to 128
    terms, halves rounded down to a multiple of 8 above), so that the sum of
    the same products has numpy's bits; ``b`` all ones gives ``a.sum()``
    (``x * 1.0`` is exact)."""
    if n < 8:
        res = 0.0
        for k in range(n):
            res += a[k] * b[k]
        return res
    if n <= 128:
        r0, r1, r2, r3 = a[0] * b[0], a[1] * b[1], a[2] * b[2], a[3] * b[3]
        r4, r5, r6, r7 = a[4] * b[4], a[5] * b[5], a[6] * b[6], a[7] * b[7]
        i = 8
        while i < n - n % 8:
            r0 += a[i] * b[i]
            r1 += a[i + 1] * b[i + 1]
            r2 += a[i + 2] * b[i + 2]
            r3 += a[i + 3] * b[i + 3]
            r4 += a[i + 4] * b[i + 4]
            r5 += a[i + 5] * b[i + 5]
            r6 += a[i + 6] * b[i + 6]
            r7 += a[i + 7] * b[i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[i] * b[i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return pairwise_sum(a, b, n2) + pairwise_sum(a[n2:], b[n2:], n - n2)
