"""numba's on-disk cache is keyed to the source of every kernel module (pkmlab._kernel_cache).

Stock numba checks a cached function against its own file only: ``par2_outputs`` (plant/par2_plant.py)
compiled against ``_fk`` (robots/par2.py) keeps the old ``_fk`` after robots/par2.py is edited (shown
on a copy of the package without pkmlab's keying when the keying was written; that demonstration, two
more fresh processes and a compile, is no longer rerun: it tests numba, not pkmlab). The end-to-end
test shows that with the keying the edit is compiled in. Each run is a fresh process on a copy of the
source (other edits of the working tree must not change the hash under the test) with a private
NUMBA_CACHE_DIR.
"""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pkmlab import _kernel_cache as kc

SRC = Path(__file__).resolve().parents[1] / "src" / "pkmlab"

# Appended to robots/par2.py of a copy: the callee kernel now doubles the plate's x. Appending (rather
# than editing a line in place) keeps the test independent of the body of _fk; to numba the file
# changed either way.
EDIT = '''

# --- edited by tests/test_kernel_cache.py ---
_fk_before_edit = _fk


@njit(cache=True)
def _fk(p, q, assembly, x_out):
    st = _fk_before_edit(p, q, assembly, x_out)
    x_out[0] *= 2.0
    return st
'''

# A kernel of plant/ calling kernels of robots/: the plate position at a fixed state of the PAR2.
CHILD = r'''
import json, os, sys, time
if sys.argv[1] == "numba-first":
    import numba  # numba reads NUMBA_CACHE_DIR before pkmlab sets it
import numpy as np
try:
    from pkmlab import _kernel_cache as kc
except ImportError:  # the copy with numba's stock caching
    kc = None
cached_before = kc and kc.kernels_cached()
from pkmlab.plant.par2_plant import par2_outputs
from pkmlab.robots.par2 import Par2Params
import numba.core.config
# the parameters, not Par2(): its workspace check would run (and compile) the edited _fk in this process
# first, and the JIT linker would then resolve the cached caller's _fk to that one
params = Par2Params()
y = np.array([0.3, -0.2, 0.1, 0.2, 0.5, -0.4, 0.0])
x = np.empty(2)
xdd = np.empty(2)
t = time.perf_counter()
st = par2_outputs(params.vector(), float(params.assembly_mode), y, x, xdd)
print(json.dumps({"status": int(st), "x": x.tolist(), "call_s": time.perf_counter() - t,
                  "cached_before": cached_before, "cached_after": kc and kc.kernels_cached(),
                  "cache_dir": kc and kc.CACHE_DIR, "numba_cache_dir": numba.core.config.CACHE_DIR,
                  "env": {k: v for k, v in os.environ.items() if k.startswith(("NUMBA_", "PKMLAB_"))}}))
'''


def _copy_package(root: Path) -> Path:
    dst = root / "src" / "pkmlab"
    shutil.copytree(SRC, dst, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    return dst


def _run(src: Path, cache_dir: Path, order: str = "pkmlab-first", env_extra=None) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "PKMLAB_"))}
    env.update(PYTHONPATH=str(src.parent), NUMBA_CACHE_DIR=str(cache_dir), **(env_extra or {}))
    out = subprocess.run([sys.executable, "-c", CHILD, order], env=env, cwd=src.parents[1],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["status"] == 0
    return res


def _cache_files(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


@pytest.mark.slow(reason="about 8 s on the 2-core machine")
def test_an_edited_callee_kernel_is_recompiled_into_its_caller(tmp_path):
    t0 = time.perf_counter()
    keyed = _copy_package(tmp_path / "keyed")
    keyed_nc = tmp_path / "nc-keyed"

    # before the edit: par2_outputs compiled and cached with the original _fk
    before = _run(keyed, keyed_nc)
    folder = Path(before["cache_dir"])
    assert folder.parent == keyed_nc and kc._is_ours(folder.name, kc.PREFIX_USER)
    assert before["numba_cache_dir"] == str(folder)
    assert not before["cached_before"] and before["cached_after"]

    # warm: numba imported before pkmlab, with the environment a child of a pkmlab process inherits
    # (NUMBA_CACHE_DIR already points at the hash folder): same folder, loaded, nothing compiled
    files = _cache_files(keyed_nc)
    warm = _run(keyed, folder, order="numba-first", env_extra={
        "PKMLAB_NUMBA_CACHE_DIR": str(folder), "PKMLAB_USER_NUMBA_CACHE_DIR": str(keyed_nc)})
    assert warm["cache_dir"] == str(folder) and warm["numba_cache_dir"] == str(folder)
    assert warm["cached_before"] and warm["x"] == before["x"]
    assert _cache_files(keyed_nc) == files, "the warm run compiled (or wrote) kernels"

    with open(keyed / "robots" / "par2.py", "a") as f:
        f.write(EDIT)

    # keyed: the edit changes the hash, so a new folder and a fresh compile with the new _fk
    after = _run(keyed, keyed_nc, order="numba-first")
    assert after["cache_dir"] != str(folder) and Path(after["cache_dir"]).parent == keyed_nc
    assert after["numba_cache_dir"] == after["cache_dir"]
    assert not after["cached_before"] and after["cached_after"]
    assert after["x"] == pytest.approx([2.0 * before["x"][0], before["x"][1]], rel=1e-12, abs=1e-15)
    assert folder.is_dir()  # the old folder is pruned only after 30 days without use
    print(f"kernel cache test: {time.perf_counter() - t0:.1f} s")


def test_the_hash_follows_kernel_modules_and_what_they_import_only(tmp_path):
    pkg = _copy_package(tmp_path)
    sources = kc.kernel_sources(str(pkg))
    for rel in ("robots/par2.py", "plant/par2_plant.py", "simulation/delta_loop.py",  # kernels
                "plant/base.py", "simulation/closed_loop.py"):  # constants frozen into kernels
        assert rel in sources
    assert not any(s.startswith(("cli/", "studies/", "analysis/", "report/")) for s in sources)
    h0 = kc.source_hash(str(pkg))
    assert h0 == kc.source_hash(str(pkg)) and len(h0) == 64

    def append(rel, text="\n# edited\n"):
        with open(pkg / rel, "a") as f:
            f.write(text)
        return kc.source_hash(str(pkg))

    assert append("cli/runs.py") == h0
    assert append("studies/runs.py") == h0
    (pkg / "notes.py").write_text("x = 1\n")  # a new module no kernel imports
    assert kc.source_hash(str(pkg)) == h0
    h1 = append("plant/base.py", "\nPLANT_OK = 0\n")
    assert h1 != h0
    h2 = append("robots/par2.py")
    assert h2 not in (h0, h1)
    (pkg / "plant" / "new_kernels.py").write_text("from numba import njit\n")  # a new kernel module
    assert kc.source_hash(str(pkg)) not in (h0, h1, h2)


def test_the_package_is_keyed_and_hashing_is_cheap():
    assert kc.CACHE_DIR is not None and os.path.basename(kc.CACHE_DIR)[-kc.HASH_LEN:] == kc.SOURCE_HASH[:16]
    assert os.environ["NUMBA_CACHE_DIR"] == kc.CACHE_DIR
    import numba.core.config

    assert numba.core.config.CACHE_DIR == kc.CACHE_DIR
    assert isinstance(kc.kernels_cached(), bool)
    t = time.perf_counter()
    for _ in range(10):
        kc._hash(kc.PACKAGE_DIR)
    assert (time.perf_counter() - t) / 10 < 0.05  # a few ms in practice; generous for a loaded machine


def test_prune_removes_only_old_folders_of_its_own(tmp_path):
    old = time.time() - kc.PRUNE_AGE_S - 86400

    def folder(name, marker=True, age=None):
        d = tmp_path / name
        d.mkdir()
        (d / "data.nbc").write_bytes(b"x")
        if marker:
            (d / kc.MARKER).write_text("")
            if age is not None:
                os.utime(d / kc.MARKER, (age, age))
        return d

    current = folder("pkmlab-" + "0" * 16)
    stale = folder("pkmlab-" + "1" * 16, age=old)
    recent = folder("pkmlab-" + "2" * 16)
    unmarked = folder("pkmlab-" + "3" * 16, marker=False)
    other_prefix = folder("numba-" + "4" * 16, age=old)
    other_name = folder("pkmlab-" + "5" * 15 + "g", age=old)
    users = folder("pkmlab-results", age=old)
    kc._prune(str(current))
    assert not stale.exists()
    for d in (current, recent, unmarked, other_prefix, other_name, users):
        assert d.exists(), d.name


def test_an_unwritable_cache_dir_falls_back_to_a_temp_folder(tmp_path, monkeypatch):
    import tempfile

    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(blocker))
    monkeypatch.delenv(kc._ENV_CHOSEN, raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    got = kc._choose("a" * 16, "info")
    assert got is not None and Path(got).parent.parent == tmp_path / "tmp" and Path(got).name == "numba-" + "a" * 16
    assert (Path(got) / kc.MARKER).read_text() == "info"
