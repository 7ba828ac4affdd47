"""Test-session set-up shared by every test module.

Every test runs with its own cache and build folders (``COSIM_CACHE_DIR``, ``COSIM_BUILD_DIR``) in
the session's temporary folder: FMU extraction, the plant's compiled kernel, the flow fit and the
plant FMU built on demand never touch the user's ~/.cache or a build/ folder in the working tree.
Child processes (``cosim`` commands, controller servers, sweep workers) inherit the variables.
"""

import os

import pytest


@pytest.fixture(autouse=True, scope="session")
def isolated_cache(tmp_path_factory):
    """COSIM_CACHE_DIR and COSIM_BUILD_DIR point into the session's temporary folder."""
    saved = {k: os.environ.get(k) for k in ("COSIM_CACHE_DIR", "COSIM_BUILD_DIR")}
    os.environ["COSIM_CACHE_DIR"] = str(tmp_path_factory.mktemp("cosim_cache"))
    os.environ["COSIM_BUILD_DIR"] = str(tmp_path_factory.mktemp("cosim_build"))
    yield
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
