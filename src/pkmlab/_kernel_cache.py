"""Key numba's on-disk cache to the source of every kernel module, so that no run uses a stale kernel.

numba's cache (``@njit(cache=True)``) checks a cached function against its own file only: a compiled
loop that calls or inlines a kernel of another module keeps the old callee after that module is edited.
This module, imported first by ``pkmlab/__init__.py`` (before any kernel module, hence before any
``@njit`` decoration), computes a SHA-256 over

* the bytes of every *kernel module* of the package (a ``.py`` file with an ``import numba`` /
  ``from numba ...`` statement) and of every pkmlab module they import, transitively (the constants
  that the kernels freeze at compile time, e.g. ``plant/base.py``'s status codes, live there),
  each with its relative path;
* numba's version (its ``.dist-info`` name) and the Python version,

and points numba's cache at a folder named by that hash:

* ``$NUMBA_CACHE_DIR/pkmlab-<hash16>`` if the user set ``NUMBA_CACHE_DIR`` (used as the parent);
* ``$XDG_CACHE_HOME/pkmlab/numba-<hash16>`` (default ``~/.cache/pkmlab/numba-<hash16>``) otherwise;
* ``<tempdir>/pkmlab-<uid>/numba-<hash16>`` when neither is writable.

Any edit of a kernel module (or of a module it imports) gives a new, empty folder, so everything is
recompiled; editing anything else (the CLI, studies, analyses, reports) keeps the cache. numba reads
``NUMBA_CACHE_DIR`` into ``numba.core.config.CACHE_DIR`` when it is first imported, and its
``UserProvidedCacheLocator`` reads ``config.CACHE_DIR`` when a ``cache=True`` function is decorated;
so the variable is set for a later ``import numba`` (and for child processes), and
``config.CACHE_DIR`` is set directly when numba was imported before pkmlab. numba's cache directory is
process-wide: other ``cache=True`` code run in the same process caches into the same folder.

A folder created here holds a marker file (``.pkmlab-kernel-cache``, touched at most daily while in
use); when a new folder is created, sibling folders with exactly this naming pattern and a marker
untouched for more than 30 days are removed. Nothing else is ever deleted.

Several processes, one folder (pytest-xdist workers, the workers of a sweep, a dask cluster, two
pkmlab commands at once). numba's ``IndexDataCacheFile.save`` is a read-modify-write: it reads the
function's index (``<function>-<line>.pyXY.nbi``: numba's version, the source file's stamp, and a
dict {(signature, target, bytecode hash): data file name}), picks the first name
``<function>-<line>.pyXY.<n>.nbc`` that the index does not use, writes the index and then the data
file (each through a temporary file and an atomic ``os.replace``). Two processes saving different
overloads of one function at once both read the same index: the last index written wins, so one
entry is lost (compiled again by the next run that needs it), and both pick the
same data file name, so the surviving entry can name a file holding the other overload's code; numba
then loads it for the wrong signature (silent garbage or a crash, not a recompile). ``load`` (index,
then data file) copes with a data file that is missing (a recompile) but not with one replaced by
another key's data, which happens whenever names are reused: after that race, or when an index whose
stamp or numba version does not match is discarded and its names are reused (the stamp is a SHA-256
of the source file's content; within a folder of this module's hash it cannot differ, except for
code of other projects sharing the folder). So this module wraps, once per process (a marker on the
wrapper: importing or reloading it again wraps nothing):

* ``IndexDataCacheFile.save`` under an exclusive ``fcntl.flock`` on ``.pkmlab-index.lock`` in the
  function's cache folder (numba's subfolder per source directory, next to the index): the
  index read, the choice of the data file name, the index write and the data write are one step;
* ``IndexDataCacheFile.load`` under a shared lock on the same file: the index and the data file it
  names are read as one consistent pair, never between a writer's index and data writes.

A lock is held for a save's pickling and two file writes (milliseconds), never during a compilation,
and only one lock at a time, so it cannot deadlock; concurrent loads do not wait for each other.
numba itself is not imported by ``import pkmlab``: a ``sys.meta_path`` hook installs the wrap right
after ``numba.core.caching`` is first executed (directly, if numba was imported before pkmlab), then
removes itself. The wrap applies to every ``cache=True`` function of the process (it only adds the
lock). When the lock file cannot be opened or locked (a read-only folder, a file system without
locks) the call goes on unlocked, as stock numba does. Without ``fcntl`` (Windows) nothing is wrapped
(``INDEX_LOCK`` is False): processes sharing a folder there have numba's own, unlocked behaviour.

Cost at import: a walk of the package, a read of its ``.py`` files (~50, 0.6 MB) and a hash of the
kernel sources, about 3 ms (plus loading hashlib, which numba needs anyway); numba is not imported.
A locked save or load costs an ``open`` and a ``flock`` (microseconds).
"""

from __future__ import annotations

import hashlib
import os
import sys
import time

__all__ = ["CACHE_DIR", "INDEX_LOCK", "SOURCE_HASH", "cache_dir", "kernel_sources", "kernels_cached", "source_hash"]

PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))
PACKAGE_NAME = "pkmlab"
HASH_LEN = 16
PREFIX_DEFAULT = "numba-"  # <user cache>/pkmlab/numba-<hash16>, <tempdir>/pkmlab-<uid>/numba-<hash16>
PREFIX_USER = "pkmlab-"  # $NUMBA_CACHE_DIR/pkmlab-<hash16>
MARKER = ".pkmlab-kernel-cache"
LOCK_NAME = ".pkmlab-index.lock"  # in each numba cache subfolder (next to the .nbi/.nbc files)
_CACHING = "numba.core.caching"
PRUNE_AGE_S = 30 * 86400.0
_TOUCH_EVERY_S = 86400.0
# The folder chosen here and the user's own NUMBA_CACHE_DIR, exported so that a child process that
# inherits our NUMBA_CACHE_DIR does not take it for the user's parent folder.
_ENV_CHOSEN = "PKMLAB_NUMBA_CACHE_DIR"
_ENV_USER = "PKMLAB_USER_NUMBA_CACHE_DIR"
_HEX = frozenset("0123456789abcdef")


# ---------------------------------------------------------------------------
# The hash
# ---------------------------------------------------------------------------


def _read_sources(root: str) -> dict[str, bytes]:
    """Every .py file under root: {relative posix path: bytes} (no __pycache__, no hidden folders)."""
    out: dict[str, bytes] = {}
    stack = [("", root)]
    while stack:
        rel_dir, path = stack.pop()
        with os.scandir(path) as it:
            for e in it:
                name = e.name
                if e.is_dir(follow_symlinks=False):
                    if name != "__pycache__" and not name.startswith("."):
                        stack.append((rel_dir + name + "/", e.path))
                elif name.endswith(".py"):
                    with open(e.path, "rb") as f:
                        out[rel_dir + name] = f.read()
    return out


def _statements(data: bytes):
    """The stripped lines of a source that start with ``import`` or ``from`` (no tokenizer, no regex:
    only the lines holding the word ``import`` are looked at)."""
    i = data.find(b"import")
    while i != -1:
        start = data.rfind(b"\n", 0, i) + 1
        end = data.find(b"\n", i)
        if end == -1:
            end = len(data)
        s = data[start:end].strip()
        if s.startswith((b"import ", b"from ")):
            yield s
        i = data.find(b"import", end)


def _is_kernel_module(data: bytes) -> bool:
    """True when the source imports numba (``import numba``, ``from numba import njit``, ...)."""
    if b"numba" not in data:
        return False
    for s in _statements(data):
        words = s.split(None, 2)
        if len(words) > 1 and (words[1] == b"numba" or words[1].startswith((b"numba.", b"numba,"))):
            return True
    return False


def _module_file(parts: list[str], files) -> str | None:
    """The file of module ``parts`` (relative to the package root), if it is one of ``files``."""
    if not parts:
        return "__init__.py" if "__init__.py" in files else None
    base = "/".join(parts)
    for cand in (base + ".py", base + "/__init__.py"):
        if cand in files:
            return cand
    return None


def _package_parts(rel: str) -> list[str]:
    """The package (as path parts relative to the root) that module file ``rel`` belongs to."""
    return rel.split("/")[:-1]


def _add_module(parts: list[str], files, found: set[str]) -> str | None:
    """Add the file of module ``parts`` and the ``__init__.py`` of the packages on the way (imported
    too) to ``found``; return the module's file (None if not a package file)."""
    for i in range(len(parts)):
        init = "/".join(parts[:i] + ["__init__.py"])
        if init in files:
            found.add(init)
    f = _module_file(parts, files)
    if f is not None:
        found.add(f)
    return f


def _imported_files(rel: str, data: bytes, files) -> set[str]:
    """pkmlab files imported by module ``rel``: relative and absolute imports at any indentation
    (function-local ones too), with the ``__init__.py`` of every package on the way. A name imported
    from a package (``from . import x``) counts when it is a submodule, if it is on the statement's
    first line."""
    found: set[str] = set()
    pkg = _package_parts(rel)
    for s in _statements(data):
        words = s.split()
        if len(words) < 2:
            continue
        w1 = words[1]
        if words[0] == b"from":
            if w1.startswith(b"."):
                mod = w1.decode("ascii", "replace")
                rest = mod.lstrip(".")
                up = len(mod) - len(rest) - 1
                if up > len(pkg):
                    continue
                parts = pkg[: len(pkg) - up] + (rest.split(".") if rest else [])
            elif w1 == b"pkmlab" or w1.startswith(b"pkmlab."):
                parts = w1.decode("ascii", "replace").split(".")[1:]
            else:
                continue
            f = _add_module(parts, files, found)
            if f is not None and f.endswith("__init__.py") and len(words) > 3:
                names = b" ".join(words[3:]).replace(b"(", b" ").replace(b")", b" ")
                for name in names.split(b","):
                    name = name.split()
                    if name:
                        _add_module(parts + [name[0].decode("ascii", "replace")], files, found)
        elif b"pkmlab" in s:  # import pkmlab.x.y [as z], ...
            for item in b" ".join(words[1:]).split(b","):
                item = item.split()
                if item and (item[0] == b"pkmlab" or item[0].startswith(b"pkmlab.")):
                    _add_module(item[0].decode("ascii", "replace").split(".")[1:], files, found)
    found.discard(rel)
    return found


def kernel_sources(root: str = PACKAGE_DIR, _files: dict[str, bytes] | None = None) -> list[str]:
    """The files the hash covers (relative paths, sorted): the kernel modules under ``root`` and the
    package modules they import, transitively."""
    files = _read_sources(root) if _files is None else _files
    todo = [rel for rel, data in files.items() if _is_kernel_module(data)]
    todo += [init for rel in list(todo) for init in _parent_inits(rel, files)]
    seen: set[str] = set()
    while todo:
        rel = todo.pop()
        if rel in seen:
            continue
        seen.add(rel)
        todo.extend(_imported_files(rel, files[rel], files) - seen)
    return sorted(seen)


def _parent_inits(rel: str, files) -> list[str]:
    parts = _package_parts(rel)
    out = []
    for i in range(len(parts) + 1):
        init = "/".join(parts[:i] + ["__init__.py"])
        if init in files and init != rel:
            out.append(init)
    return out


def _numba_id() -> str:
    """numba's version without importing numba: the name of its .dist-info folder (else a hash of
    numba/_version.py, else its location)."""
    mod = sys.modules.get("numba")
    init = getattr(mod, "__file__", None) if mod is not None else None
    if not init:
        from importlib.machinery import PathFinder

        spec = PathFinder.find_spec("numba")
        init = spec.origin if spec is not None else None
    if not init:
        return "numba:missing"
    pkg = os.path.dirname(os.path.abspath(init))
    site = os.path.dirname(pkg)
    try:
        names = sorted(n for n in os.listdir(site)
                       if n.startswith("numba-") and n[6:7].isdigit() and n.endswith(".dist-info"))
    except OSError:
        names = []
    if names:
        return ",".join(names)
    try:
        with open(os.path.join(pkg, "_version.py"), "rb") as f:
            return "numba:_version.py:" + hashlib.sha256(f.read()).hexdigest()
    except OSError:
        return "numba:" + pkg


def source_hash(root: str = PACKAGE_DIR) -> str:
    """SHA-256 (hex) over the kernel sources under ``root`` (see ``kernel_sources``), numba's version
    and the Python version."""
    return _hash(root)[0]


def _hash(root: str) -> tuple[str, list[str], str]:
    files = _read_sources(root)
    rels = kernel_sources(root, files)
    numba_id = _numba_id()
    h = hashlib.sha256()
    h.update(b"pkmlab-kernel-cache-v1\0")
    h.update(sys.version.encode() + b"\0" + sys.implementation.cache_tag.encode() + b"\0")
    h.update(numba_id.encode() + b"\0")
    for rel in rels:
        data = files[rel]
        h.update(rel.encode() + b"\0" + str(len(data)).encode() + b"\0")
        h.update(data)
    return h.hexdigest(), rels, numba_id


# ---------------------------------------------------------------------------
# The folder
# ---------------------------------------------------------------------------


def _user_cache_home() -> str:
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if xdg and os.path.isabs(xdg):
        return xdg
    if os.name == "nt" and os.environ.get("LOCALAPPDATA"):
        return os.environ["LOCALAPPDATA"]
    return os.path.join(os.path.expanduser("~"), ".cache")


def _temp_parent() -> str:
    import tempfile

    uid = os.getuid() if hasattr(os, "getuid") else os.environ.get("USERNAME", "user")
    return os.path.join(tempfile.gettempdir(), f"pkmlab-{uid}")


def _user_numba_cache_dir() -> str:
    """The NUMBA_CACHE_DIR the user set ('' for none), seeing through one inherited from a parent
    pkmlab process."""
    env = os.environ
    user = env.get("NUMBA_CACHE_DIR", "")
    if user and user == env.get(_ENV_CHOSEN):
        user = env.get(_ENV_USER, "")
    return user


def _is_ours(name: str, prefix: str) -> bool:
    return (len(name) == len(prefix) + HASH_LEN and name.startswith(prefix)
            and set(name[len(prefix):]) <= _HEX)


def _prepare(folder: str, info: str) -> bool:
    """Make ``folder`` (a hash folder) usable: create it with its marker, or touch the marker. False
    if it cannot be written."""
    marker = os.path.join(folder, MARKER)
    try:
        st = os.stat(marker)
    except OSError:
        st = None
    if st is not None:
        if time.time() - st.st_mtime > _TOUCH_EVERY_S:
            try:
                os.utime(marker)
            except OSError:
                pass
        return os.access(folder, os.W_OK | os.X_OK)
    created = not os.path.isdir(folder)
    try:
        os.makedirs(folder, exist_ok=True)
        if not os.access(folder, os.W_OK | os.X_OK):
            return False
        with open(marker, "w", encoding="utf-8") as f:
            f.write(info)
    except OSError:
        return False
    if created:
        _prune(folder)
    return True


def _prune(current: str) -> None:
    """Remove the siblings of ``current`` that this module created (exact naming pattern and marker
    file) and that have not been used for PRUNE_AGE_S."""
    parent, name = os.path.split(current)
    prefix = name[: len(name) - HASH_LEN]
    now = time.time()
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return
    for e in entries:
        if e.path == current or not _is_ours(e.name, prefix):
            continue
        try:
            if not e.is_dir(follow_symlinks=False):
                continue
            if now - os.lstat(os.path.join(e.path, MARKER)).st_mtime <= PRUNE_AGE_S:
                continue
        except OSError:  # no marker: not ours, keep it
            continue
        import shutil

        shutil.rmtree(e.path, ignore_errors=True)


def _choose(hash16: str, info: str) -> str | None:
    user = _user_numba_cache_dir()
    if user:
        folder = os.path.join(os.path.abspath(os.path.expanduser(user)), PREFIX_USER + hash16)
    else:
        folder = os.path.join(_user_cache_home(), "pkmlab", PREFIX_DEFAULT + hash16)
    if _prepare(folder, info):
        return folder
    folder = os.path.join(_temp_parent(), PREFIX_DEFAULT + hash16)  # imports tempfile: only here
    return folder if _prepare(folder, info) else None


def _configure() -> tuple[str, str | None, list[str]]:
    full, rels, numba_id = _hash(PACKAGE_DIR)
    hash16 = full[:HASH_LEN]
    info = (f"pkmlab numba kernel cache (created by {__name__}; safe to delete)\n"
            f"sha256 {full}\npython {sys.version.split()[0]} ({sys.implementation.cache_tag})\n"
            f"{numba_id}\nsource {PACKAGE_DIR}\nfiles:\n" + "".join(f"  {r}\n" for r in rels))
    user = _user_numba_cache_dir()
    folder = _choose(hash16, info)
    if folder is None:
        import warnings

        warnings.warn("pkmlab: no writable folder for numba's kernel cache; numba falls back to its "
                      "own cache, which can serve stale kernels after an edit", RuntimeWarning, stacklevel=2)
        return full, None, rels
    os.environ[_ENV_USER] = user
    os.environ[_ENV_CHOSEN] = folder
    os.environ["NUMBA_CACHE_DIR"] = folder  # read by numba at its first import (also by child processes)
    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba already imported: its UserProvidedCacheLocator reads config.CACHE_DIR
        config.CACHE_DIR = folder  # when each cache=True function is decorated
    return full, folder, rels


try:
    SOURCE_HASH, CACHE_DIR, _SOURCES = _configure()
except Exception as exc:  # never break `import pkmlab` (e.g. imported from a zip: no folder to walk)
    import warnings

    warnings.warn(f"pkmlab: could not key numba's kernel cache to the sources ({exc!r}); numba's own "
                  "cache can serve stale kernels after an edit", RuntimeWarning, stacklevel=2)
    SOURCE_HASH, CACHE_DIR, _SOURCES = None, None, []


# ---------------------------------------------------------------------------
# Several processes, one cache: a file lock around numba's index updates
# ---------------------------------------------------------------------------


def _lock(folder: str, exclusive: bool):
    """An open descriptor on ``folder``'s lock file holding an exclusive (or shared) ``flock``,
    or None when the file cannot be opened or locked (then the caller goes on unlocked, as numba
    does)."""
    path = os.path.join(folder, LOCK_NAME)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        try:  # a read-only cache folder prepared by someone else: a shared lock needs no write access
            fd = os.open(path, os.O_RDONLY)
        except OSError:
            return None
    try:
        _fcntl.flock(fd, _fcntl.LOCK_EX if exclusive else _fcntl.LOCK_SH)
    except OSError:  # e.g. ENOLCK on a network file system without locks
        os.close(fd)
        return None
    return fd


def _with_lock(method, exclusive: bool):
    def locked(self, *args, **kwargs):
        folder = getattr(self, "_cache_path", None)  # numba's private attribute: if renamed, no lock
        fd = _lock(folder, exclusive) if isinstance(folder, str) else None
        try:
            return method(self, *args, **kwargs)
        finally:
            if fd is not None:
                os.close(fd)  # releases the lock

    locked.__name__, locked.__qualname__ = method.__name__, method.__qualname__
    locked.__doc__ = (method.__doc__ or "") + "\n(pkmlab: under the lock file of the cache folder)"
    locked.__wrapped__ = method
    locked._pkmlab_index_lock = True
    return locked


def _install_index_lock(caching) -> bool:
    """Wrap ``caching.IndexDataCacheFile.save`` (exclusive lock) and ``.load`` (shared lock), once:
    a second import of this module finds the marker and wraps nothing. True if the lock is in place."""
    cls = getattr(caching, "IndexDataCacheFile", None)
    if _fcntl is None or cls is None:
        return False
    for name, exclusive in (("save", True), ("load", False)):
        method = getattr(cls, name)
        if not _is_locked(method):
            setattr(cls, name, _with_lock(method, exclusive))
    return True


def _is_locked(method) -> bool:
    """True if ``method`` is our wrapper or wraps it (a second lock would wait for the first:
    ``flock`` locks of two descriptors conflict even within one process)."""
    for _ in range(20):
        if getattr(method, "_pkmlab_index_lock", False):
            return True
        method = getattr(method, "__wrapped__", None)
        if method is None:
            return False
    return False


class _NumbaCachingHook:
    """A ``sys.meta_path`` finder that installs the lock right after ``numba.core.caching`` is
    executed (numba is imported by the first kernel module, not by ``import pkmlab``), then leaves
    ``sys.meta_path``."""

    _pkmlab_index_lock_hook = True
    _busy = False  # another finder that asks the finders of sys.meta_path in turn asks this one again

    def find_spec(self, fullname, path=None, target=None):
        if fullname != _CACHING or self._busy:
            return None
        self._busy = True  # (the import system holds the module's import lock: one thread at a time)
        try:
            for finder in sys.meta_path:  # the other finders, in order, as the import system would
                if finder is self or getattr(finder, "_pkmlab_index_lock_hook", False):
                    continue
                find = getattr(finder, "find_spec", None)
                spec = find(fullname, path, target) if find is not None else None
                if spec is not None:
                    break
            else:
                return None
        finally:
            self._busy = False
        loader = spec.loader
        exec_module = getattr(loader, "exec_module", None)
        if exec_module is None:  # cannot happen with a normal install: import it unlocked
            return spec

        def exec_and_lock(module):
            exec_module(module)
            _remove_hooks()  # during the module's execution, not while a finder loop runs
            _install_index_lock(module)

        loader.exec_module = exec_and_lock  # on this spec's own loader object
        return spec


def _remove_hooks() -> None:
    sys.meta_path[:] = [f for f in sys.meta_path if not getattr(f, "_pkmlab_index_lock_hook", False)]


def _setup_index_lock() -> bool:
    if _fcntl is None:
        return False
    caching = sys.modules.get(_CACHING)
    if caching is not None:  # numba imported before pkmlab
        return _install_index_lock(caching)
    if not any(getattr(f, "_pkmlab_index_lock_hook", False) for f in sys.meta_path):
        sys.meta_path.insert(0, _NumbaCachingHook())
    return True


try:
    import fcntl as _fcntl
except ImportError:  # Windows: numba's own, unlocked index updates
    _fcntl = None
try:
    INDEX_LOCK = _setup_index_lock()
except Exception as exc:  # never break `import pkmlab`
    import warnings

    warnings.warn(f"pkmlab: could not lock numba's cache index ({exc!r}); parallel processes sharing "
                  "the cache can lose or mix up entries", RuntimeWarning, stacklevel=2)
    INDEX_LOCK = False


def cache_dir() -> str | None:
    """The folder numba caches pkmlab's kernels in (None if none was writable)."""
    return CACHE_DIR


def _numba_subfolders() -> list[str]:
    """The subfolders numba uses in CACHE_DIR for pkmlab's kernel modules (numba's
    ``_CacheLocator.get_suitable_cache_subpath``: '<dir name>_<sha1 of the dir path>')."""
    dirs = {os.path.dirname(os.path.join(PACKAGE_DIR, rel)) for rel in _SOURCES}
    out = []
    for d in sorted(dirs):
        d = os.path.abspath(d)
        out.append(os.path.join(CACHE_DIR, os.path.basename(d) + "_" + hashlib.sha1(d.encode()).hexdigest()))
    return out


def kernels_cached() -> bool:
    """True when the cache folder of the current source hash already holds compiled pkmlab kernels
    (an index file ``*.nbi``), i.e. this run will not compile them all from scratch."""
    if CACHE_DIR is None:
        return False
    for sub in _numba_subfolders():
        try:
            with os.scandir(sub) as it:
                if any(e.name.endswith(".nbi") for e in it):
                    return True
        except OSError:
            continue
    return False
