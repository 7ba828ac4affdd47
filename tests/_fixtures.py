"""Fixtures for the master's tests (imported by the test modules that need them)."""

import shutil
from pathlib import Path

import pytest

HERE = Path(__file__).parent


@pytest.fixture(scope="session")
def probe_fmu(tmp_path_factory) -> Path:
    """The exchange-semantics probe FMU (tests/fmus/cosim_exchange_probe.py), built with pythonfmu."""
    from pythonfmu.builder import FmuBuilder

    out = tmp_path_factory.mktemp("probe_fmu")
    src = out / "cosim_exchange_probe.py"
    shutil.copy(HERE / "fmus" / "cosim_exchange_probe.py", src)
    path = FmuBuilder.build_FMU(src, dest=out)
    return Path(path)
