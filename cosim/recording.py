"""Observers that record a run: an incremental CSV time-series writer and the run manifest.

The time series is written in chunks as the run goes, so a crash loses at most the last chunk
(``CHUNK`` rows). Values are printed with 17 significant digits: a float64 read back is the same bit
pattern, and two runs of the same scenario give byte-identical files.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

CHUNK = 500


class TimeseriesWriter:
    """Preallocated row buffer, flushed to ``timeseries.csv`` every CHUNK rows."""

    def __init__(self, path: Path, columns: list[str]):
        self.path = path
        self.columns = list(columns)
        self.buf = np.empty((CHUNK, len(columns)))
        self.n = 0
        self.rows_written = 0
        self._f = open(path, "w", newline="")
        self._f.write(",".join(self.columns) + "\n")
        self._f.flush()

    def next_row(self) -> np.ndarray:
        """The buffer row to fill for the next sample (flushes first when the buffer is full)."""
        if self.n == CHUNK:
            self.flush()
        row = self.buf[self.n]
        self.n += 1
        return row

    def flush(self) -> None:
        if self.n:
            np.savetxt(self._f, self.buf[: self.n], fmt="%.17g", delimiter=",")
            self.rows_written += self.n
            self.n = 0
        self._f.flush()

    def close(self) -> None:
        if self._f.closed:
            return
        self.flush()
        os.fsync(self._f.fileno())
        self._f.close()


def read_timeseries(path: Path) -> dict[str, np.ndarray]:
    arr = np.genfromtxt(path, delimiter=",", names=True)
    if arr.shape == ():
        arr = arr.reshape(1)
    return {name: np.asarray(arr[name], dtype=float) for name in arr.dtype.names}


def write_json_atomic(path: Path, obj) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=2, sort_keys=False, default=_json_default)
        f.write("\n")
    os.replace(tmp, path)


def _json_default(o):
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def sanitize(obj):
    """Replace NaN/inf by None so the JSON is standard."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: sanitize(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [sanitize(v) for v in obj]
    return obj


def versions() -> dict[str, str]:
    from importlib import metadata

    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for pkg in ("pneumatic-cosim", "fmpy", "pythonfmu", "numpy", "scipy", "numba", "pydantic", "pandas"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
