"""The co-simulation master, its scenarios, results and campaigns (README.md, docs/architecture.md)."""

#: BLAS/OpenMP thread pools of one thread, for the processes a run starts (controllers, the figure
#: process, sweep workers) and for the ``cosim`` command itself (set before numpy loads). With
#: several processes per core, multi-threaded BLAS on the controllers' small matrices spins and
#: oversubscribes the cores (the CF design took 0.05-0.3 s instead of 0.03 s on the 2-core
#: machine), and each process's idle BLAS threads cost ~0.1 s of CPU as numpy loads. Dask's nanny
#: sets the same variables by default (distributed.nanny.pre-spawn-environ). A value already set
#: is kept.
ONE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def child_env() -> dict:
    """The environment of a Python helper process of ours: this one's, one BLAS thread (unless set),
    and the project's root first on PYTHONPATH (so that it imports this very tree)."""
    import os
    from pathlib import Path

    env = {**ONE_THREAD_ENV, **os.environ}
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env
