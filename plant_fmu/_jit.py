"""numba njit with the plant's caching policy.

numba's on-disk cache is keyed on the defining file's path and mtime only; it does not notice
changes in other modules whose functions were inlined. Inside an FMU the sources never change (a
new build gets a new, hash-named package), so there the cache is on: it lives next to the sources
in the extracted ``resources/epplant_<hash>_core/__pycache__`` and persists as long as that
extraction does. In the development tree (package ``plant_fmu``) it is off unless
PLANT_FMU_NUMBA_CACHE=1, so an edit to one physics module can never run stale compiled code.
"""
from __future__ import annotations

import os

import numba

CACHE = (__package__ or "").startswith("epplant_") or os.environ.get("PLANT_FMU_NUMBA_CACHE") == "1"


def njit(*args, **kwargs):
    """numba.njit(cache=CACHE, ...), usable as @njit or @njit(...)."""
    kwargs.setdefault("cache", CACHE)
    if len(args) == 1 and callable(args[0]):
        return numba.njit(**kwargs)(args[0])
    return numba.njit(*args, **kwargs)
