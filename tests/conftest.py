"""Test-session setup.

pytest-xdist runs the suite in two worker processes (``-n 2`` in pyproject's addopts). Both use the
normal pkmlab kernel cache folder (``pkmlab._kernel_cache``: ``$XDG_CACHE_HOME/pkmlab/numba-<hash>``,
or ``$NUMBA_CACHE_DIR/pkmlab-<hash>``), so a kernel compiled by one worker is loaded by the other
(and by the subprocesses tests start, which inherit the folder). Sharing is safe because
``pkmlab._kernel_cache`` serialises numba's cache index updates with a file lock (``fcntl.flock``):
numba's index is a read-modify-write of one file per function, which two processes compiling the
same kernel at once could otherwise interleave (a lost entry, or an entry pointing at the other's
data file; ``tests/test_kernel_cache_lock.py``).

Without ``fcntl`` (Windows) there is no lock, so there each worker keeps a cache folder of its own
(``$NUMBA_CACHE_DIR`` set here, before pkmlab is imported, so that ``pkmlab._kernel_cache`` puts its
``pkmlab-<hash>`` folder under it), at the cost of one cold compile per worker."""

import os
from pathlib import Path

try:
    import fcntl  # noqa: F401  what pkmlab._kernel_cache locks the shared cache with
except ImportError:
    _worker = os.environ.get("PYTEST_XDIST_WORKER")
    if _worker:
        _base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
            os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache"), "pkmlab")
        os.environ["NUMBA_CACHE_DIR"] = os.path.join(_base, f"pytest-{_worker}")
        os.environ.pop("PKMLAB_NUMBA_CACHE_DIR", None)  # a parent pkmlab's choice is not this worker's
        os.environ.pop("PKMLAB_USER_NUMBA_CACHE_DIR", None)
