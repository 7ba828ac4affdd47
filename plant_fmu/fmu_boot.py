"""Boot of the plant FMU's Python part: import its physics from a per-user cache folder.

The FMU's C wrapper imports this module from the FMU's ``resources/`` (where the build puts it as
``epplant_<tag>.py``, beside the physics package ``epplant_<tag>_core``) and calls :func:`load`.

numba keeps compiled code on disk keyed on the source file's path and time stamp. Importers unpack
an FMU into a fresh temporary folder (fmpy's ``simulate_fmu`` does each time), which would make
every start compile the kernel again (seconds). So the physics package is copied, once, into a
folder keyed on its content, ``<cache>/kernels/epplant_<tag>/``, and imported from there; its
compiled code then survives any number of fresh extractions. ``<cache>`` is $COSIM_CACHE_DIR, else
$XDG_CACHE_HOME/pneumatic-cosim, else ~/.cache/pneumatic-cosim. If that folder cannot be written,
the package is imported from ``resources/`` (correct, only slower to start).

This file imports nothing from the project: it is copied into the FMU as it is.
"""
from __future__ import annotations

import importlib
import os
import shutil
import sys
import tempfile
from pathlib import Path

_DONE = ".complete"


def cache_root() -> Path:
    root = os.environ.get("COSIM_CACHE_DIR")
    if root:
        return Path(root)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pneumatic-cosim"


def _install(src: Path, home: Path) -> bool:
    """Copy the package folder ``src`` into ``home`` (atomically); True when ``home`` is usable."""
    if (home / _DONE).is_file():
        return True
    try:
        home.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".install-", dir=home.parent))
        try:
            shutil.copytree(src, tmp / src.name, ignore=shutil.ignore_patterns("__pycache__"))
            (tmp / _DONE).write_text("")
            os.replace(tmp, home)
        except OSError:
            shutil.rmtree(tmp, ignore_errors=True)  # another process won the race, or no space
        return (home / _DONE).is_file()
    except OSError:
        return False


def load(resources: str):
    """Import the FMU's kernel module (``<core>.fmu_kernel``) and return it."""
    core = __name__ + "_core"
    name = core + ".fmu_kernel"
    if name in sys.modules:
        return sys.modules[name]
    home = cache_root() / "kernels" / __name__
    where = str(home) if _install(Path(resources) / core, home) else str(resources)
    if where not in sys.path:
        sys.path.insert(0, where)
    return importlib.import_module(name)
