"""Test-session setup.

pytest-xdist runs the suite in two worker processes (``-n 2`` in pyproject's addopts). Each worker
compiles pkmlab's numba kernels into a cache folder of its own (``$NUMBA_CACHE_DIR`` set here, before
pkmlab is imported, so that ``pkmlab._kernel_cache`` puts its ``pkmlab-<hash>`` folder under it):
numba's cache index is a read-modify-write of one file per function, which two processes compiling
the same kernel at once can interleave (a lost entry, or an entry pointing at the other's data
file). A folder per worker cannot; it costs one cold compile per worker, on its own core, and is
warm on the next run. Subprocesses a test starts inherit the variable, hence the worker's cache."""

import os
from pathlib import Path

_worker = os.environ.get("PYTEST_XDIST_WORKER")
if _worker:
    _base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache"), "pkmlab")
    os.environ["NUMBA_CACHE_DIR"] = os.path.join(_base, f"pytest-{_worker}")
    os.environ.pop("PKMLAB_NUMBA_CACHE_DIR", None)  # a parent pkmlab's choice is not this worker's
    os.environ.pop("PKMLAB_USER_NUMBA_CACHE_DIR", None)
