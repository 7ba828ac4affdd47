"""Test-session set-up shared by every test module.

1. SciPy's LAPACK/OpenBLAS and gfortran runtime are loaded before any test loads a pythonfmu FMU,
   as the master does (cosim/fmu.py).
2. The session ends with an immediate process exit that carries pytest's own exit status, once the
   summary is printed. pythonfmu 0.7.0's wrapper can leave the heap corrupted after a numba-compiled
   plant ran inside it, and glibc then aborts in the C libraries' exit-time destructors
   ("corrupted double-linked list"), turning a green run into exit code 134. The `cosim` command
   does the same (cosim.cli.entry); docs/plant.md records the problem.
"""

import os
import sys

import pytest
import scipy.linalg  # noqa: F401  (imported for its side effect)

_EXIT = {}


def pytest_sessionfinish(session, exitstatus):
    _EXIT["status"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    if "status" in _EXIT and not hasattr(config, "workerinput"):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT["status"])
