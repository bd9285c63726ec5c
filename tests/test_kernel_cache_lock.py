"""Two processes saving into one numba cache folder at once leave a consistent index
(pkmlab._kernel_cache's lock around numba's ``IndexDataCacheFile.save`` / ``load``).

numba's save is a read-modify-write: read the function's index, pick the first data file name the
index does not use, write the index, write the data file. Two processes saving *different* overloads
of one function at the same moment both read the same index, so one entry is lost (the last index
written wins) and both pick ``<name>.1.nbc``, so the surviving entry can point at the other
overload's data. The child below compiles two overloads of one ``cache=True`` function, then forks two
writers that, released together by a barrier, save one overload each into a fresh folder, many times;
the parent then checks every folder: both keys in the index, each pointing at data of its own
signature, and loads both overloads back through numba's cache in a fresh dispatcher.

The same child with stock numba (``run_writers(tmp_path, "unlocked", 300)``, not a test: a race
need not show on every run) lost 3 to 186 of the 600 entries and mixed up 0 to 19 on each of 9
runs on the 2-core machine (loaded); a mixed-up entry runs the other overload's code on the
arguments: ``total`` of an int64 array gave 7.4e-323, of a float64 array 4574531321501581312.
"""

import json
import os
import subprocess
import sys

import pytest

CHILD = r'''
import json, multiprocessing, os, sys

mode, root, iterations = sys.argv[1], sys.argv[2], int(sys.argv[3])
if mode == "locked":
    import pkmlab._kernel_cache as kc  # before numba, as `import pkmlab` does
    assert kc.INDEX_LOCK
import numpy as np
from numba import njit, types
from numba.core.caching import IndexDataCacheFile

if mode == "locked":
    assert IndexDataCacheFile.save._pkmlab_index_lock and IndexDataCacheFile.load._pkmlab_index_lock
else:
    assert not hasattr(IndexDataCacheFile.save, "_pkmlab_index_lock")


@njit(cache=True)
def total(a):
    s = a[0] * 0
    for x in a:
        s += x
    return s


SIGS = [(types.int64[::1],), (types.float64[::1],)]
ARGS = [np.arange(1, 6, dtype=np.int64), np.arange(1, 6, dtype=np.float64) / 4.0]
cache = total._cache
cache.disable()  # compile here whatever its own cache holds: a loaded overload has no object code to save
for s in SIGS:
    total.compile(s)
entries = []  # (key, payload): exactly what numba's Cache._save_overload hands to IndexDataCacheFile.save
for s in SIGS:
    cres = total.overloads[s]
    entries.append((cache._index_key(s, cres.library.codegen), cache._impl.reduce(cres)))
base, stamp = cache._impl.filename_base, cache._impl.locator.get_source_stamp()
folders = [os.path.join(root, str(i)) for i in range(iterations)]
for f in folders:
    os.makedirs(f)


def writer(which, barrier):
    key, payload = entries[which]
    for f in folders:
        barrier.wait()
        IndexDataCacheFile(f, base, stamp).save(key, payload)


if __name__ == "__main__":
    ctx = multiprocessing.get_context("fork")  # the compiled payloads are inherited, nothing recompiled
    barrier = ctx.Barrier(2)
    procs = [ctx.Process(target=writer, args=(i, barrier)) for i in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
    assert all(p.exitcode == 0 for p in procs), [p.exitcode for p in procs]

    lost = mixed = 0
    for f in folders:
        cf = IndexDataCacheFile(f, base, stamp)
        index = cf._load_index()
        for (key, payload) in entries:
            if key not in index:
                lost += 1
            elif cf.load(key)[3] != payload[3]:  # [3]: the signature the data was compiled for
                mixed += 1
    # end to end, as a later run would: a dispatcher that has compiled nothing loads both overloads
    # from the last folder and runs them
    loaded = []
    total.overloads.clear()  # not enough by itself: the dispatcher's C-level table keeps the old
    fresh = njit(cache=True)(total.py_func)  # entries; a fresh dispatcher of the same function
    fresh._cache._cache_file = IndexDataCacheFile(folders[-1], base, stamp)
    for s, a in zip(SIGS, ARGS):
        try:
            loaded.append(float(fresh(a)) == float(a.sum()))
        except Exception as exc:
            loaded.append(repr(exc))
    print(json.dumps({"iterations": iterations, "lost": lost, "mixed": mixed, "last_folder_runs": loaded,
                      "hits": sum(fresh.stats.cache_hits.values()),
                      "misses": sum(fresh.stats.cache_misses.values())}))
'''


def run_writers(tmp_path, mode: str, iterations: int) -> dict:
    script = tmp_path / "writers.py"
    script.write_text(CHILD)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "PKMLAB_"))}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "own")  # the function's own cache; not the folders tested
    import pkmlab

    src = os.path.dirname(os.path.dirname(os.path.abspath(pkmlab.__file__)))  # this pkmlab
    env["PYTHONPATH"] = os.pathsep.join([src] + [p for p in [env.get("PYTHONPATH")] if p])
    root = tmp_path / f"folders-{mode}"
    out = subprocess.run([sys.executable, str(script), mode, str(root), str(iterations)], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not hasattr(os, "fork") or sys.platform == "win32", reason="fcntl lock: Linux/macOS")
def test_two_processes_saving_overloads_at_once_leave_both_loadable(tmp_path):
    res = run_writers(tmp_path, "locked", 300)
    assert (res["lost"], res["mixed"]) == (0, 0), res
    assert res["last_folder_runs"] == [True, True], res
    assert (res["hits"], res["misses"]) == (2, 0), res


RELOAD = r'''
import importlib, sys
from pkmlab import _kernel_cache as kc
from numba.core.caching import IndexDataCacheFile
save, load = IndexDataCacheFile.save, IndexDataCacheFile.load
assert save._pkmlab_index_lock and load._pkmlab_index_lock
assert not hasattr(save.__wrapped__, "_pkmlab_index_lock")
assert not any(getattr(f, "_pkmlab_index_lock_hook", False) for f in sys.meta_path)
importlib.reload(kc)  # numba imported: wraps again at once, or rather finds the wrap in place
assert kc.INDEX_LOCK and (IndexDataCacheFile.save, IndexDataCacheFile.load) == (save, load)
assert not any(getattr(f, "_pkmlab_index_lock_hook", False) for f in sys.meta_path)
print("ok")
'''


@pytest.mark.skipif(sys.platform == "win32", reason="fcntl lock: Linux/macOS")
def test_the_lock_is_installed_once_when_numba_is_imported():
    out = subprocess.run([sys.executable, "-c", RELOAD], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
