"""Small compiled per-step kernels of the master (numba, cached on disk): one call instead of the
four or five NumPy calls a check would cost (docs/master.md, "The per-step path")."""

from __future__ import annotations

from numba import njit


@njit(cache=True, nogil=True)
def first_not_finite(x) -> int:
    """Index of the first NaN or inf in ``x``, or -1."""
    for i in range(x.shape[0]):
        v = x[i]
        if v - v != 0.0:  # NaN and inf give NaN
            return i
    return -1


@njit(cache=True, nogil=True)
def first_outside(x, lo, hi) -> int:
    """Index of the first x[i] not strictly inside (lo[i], hi[i]) (NaN included), or -1."""
    for i in range(x.shape[0]):
        v = x[i]
        if not (v > lo[i] and v < hi[i]):
            return i
    return -1
