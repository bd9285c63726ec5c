"""Child processes that do not outlive their parent, and a SIGTERM that unwinds like Ctrl-C.

* :func:`die_with_parent` (or :func:`pool_initializer`) as the ``initializer`` of a
  ``ProcessPoolExecutor``, ``multiprocessing.Pool`` or ``SyncManager.start``: the kernel kills the
  worker when its parent dies, even by ``kill -9`` (Linux; elsewhere only the already-dead check).
* :func:`terminate_on_sigterm` around a run in the main process: SIGTERM and SIGHUP raise
  :class:`Terminated` (a ``SystemExit``), so ``with``/``finally`` blocks -- removing a staging
  folder, stopping a pool -- run as they do on Ctrl-C, and the process exits with 128 + signal.
* :func:`shutdown_pool` when leaving a pool on an exception: cancels what is pending and stops
  the workers now (``with ProcessPoolExecutor()`` would wait for the running tasks to finish).

Typical use::

    with terminate_on_sigterm(), staged_run_dir(out, force) as tmp:
        pool = ProcessPoolExecutor(n, mp_context=ctx, initializer=die_with_parent)
        try:
            results = [f.result() for f in [pool.submit(work, tmp, i) for i in range(n)]]
        except BaseException:
            shutdown_pool(pool)
            raise
        pool.shutdown()
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from contextlib import contextmanager
from typing import Iterator

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int | None = None) -> None:
    """Make the calling (child) process die when its parent dies; exit now if it already has.

    On Linux, ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (through ctypes): the kernel sends SIGKILL to
    this process when the thread that created it exits -- the parent dying of anything, ``kill -9``
    included. Elsewhere, or if prctl is not available, that part is a no-op.

    In a multiprocessing child (``multiprocessing.parent_process()`` is set):

    * exits at once (``os._exit(1)``) if that parent is already dead (its sentinel), closing the
      race where it died before prctl;
    * if the direct parent is not that process (``forkserver`` start method: the fork server,
      which does not exit while its children hold its "alive" pipe) or prctl is unavailable, starts
      a daemon thread that waits on the parent's sentinel and SIGKILLs this process when the
      parent exits. (That thread needs the GIL to act: a task holding the GIL for long in C code
      delays it until the GIL is released.)

    Outside multiprocessing, if ``parent_pid`` is given, exits if ``os.getppid() != parent_pid``
    (pass the parent's pid recorded before forking, e.g. for a ``subprocess`` ``preexec_fn``).

    Usable directly as a pool or manager initializer: ``ProcessPoolExecutor(n,
    initializer=die_with_parent)``, ``SyncManager(ctx=ctx).start(die_with_parent)``; to combine it
    with another initializer, see :func:`pool_initializer`.
    """
    import multiprocessing

    armed = False
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError, TypeError):  # pragma: no cover (exotic libc)
            pass
    parent = multiprocessing.parent_process()
    if parent is None:
        if parent_pid is not None and os.getppid() != parent_pid:
            os._exit(1)
        return
    try:
        sentinel = parent.sentinel
        if not parent.is_alive():
            os._exit(1)
    except (OSError, ValueError):  # pragma: no cover (no sentinel)
        return
    if not armed or os.getppid() != parent.pid:
        # forkserver: our parent is the fork server, which outlives the main process as long as its
        # children (us) hold its "alive" pipe; watch the main process's sentinel instead
        threading.Thread(target=_kill_self_on_eof, args=(sentinel,), name="pkmlab-die-with-parent",
                         daemon=True).start()


def _kill_self_on_eof(sentinel) -> None:
    """Block until the parent's sentinel becomes readable (the parent exited), then SIGKILL self."""
    from multiprocessing.connection import wait

    try:
        wait([sentinel])
    except (OSError, ValueError):  # pragma: no cover
        return
    os.kill(os.getpid(), getattr(signal, "SIGKILL", signal.SIGTERM))


def pool_initializer(*more) -> None:
    """:func:`die_with_parent`, then each callable in ``more`` (called without arguments; they must
    be picklable, i.e. module-level functions), e.g.
    ``ProcessPoolExecutor(n, initializer=pool_initializer, initargs=(_worker_init,))``."""
    die_with_parent()
    for fn in more:
        fn()


class Terminated(SystemExit):
    """Raised in the main thread by :func:`terminate_on_sigterm` on SIGTERM or SIGHUP. A
    ``SystemExit`` whose code is 128 + the signal number (143 for SIGTERM, 129 for SIGHUP), so an
    uncaught one exits the way the signal's default action is reported by shells; ``signum`` is
    the signal. Not caught by ``except Exception``."""

    def __init__(self, signum: int):
        super().__init__(128 + int(signum))
        self.signum = int(signum)

    def __str__(self) -> str:
        try:
            name = signal.Signals(self.signum).name
        except ValueError:  # pragma: no cover
            name = str(self.signum)
        return f"terminated by {name}"


_SIGNALS = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None)


@contextmanager
def terminate_on_sigterm() -> Iterator[None]:
    """While inside, SIGTERM and SIGHUP raise :class:`Terminated` in the main thread.

    Only the first signal raises; later ones are ignored until the block is left, so the cleanup
    that the first one started is not interrupted (``kill -9`` still ends everything). A child
    forked inside the block that inherited the handler gets the default action instead (it dies).
    The previous handlers are restored on exit. Outside the main thread (where Python cannot set
    handlers) this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    owner = os.getpid()
    fired = []

    def handler(signum, frame):
        if os.getpid() != owner:  # a forked child: die as if no handler were set
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        if fired:
            return
        fired.append(signum)
        raise Terminated(signum)

    previous = {}
    try:
        for s in _SIGNALS:
            previous[s] = signal.signal(s, handler)
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)


def shutdown_pool(executor, grace: float = 0.2) -> None:
    """Stop a process pool now: for use when leaving it on an exception (Ctrl-C, SIGTERM, an error).

    ``concurrent.futures.ProcessPoolExecutor``: ``shutdown(wait=False, cancel_futures=True)``, then
    the workers still alive after ``grace`` seconds (the idle ones exit by themselves; the busy ones
    would finish their task first) get SIGTERM, and SIGKILL one second later if still there; returns
    once they have exited (at most about ``grace`` + 2 s). ``multiprocessing.pool.Pool``:
    ``terminate()``. Never raises for a pool already shut down or broken.
    """
    if not hasattr(executor, "_processes") and hasattr(executor, "terminate"):
        executor.terminate()
        return
    procs = list((getattr(executor, "_processes", None) or {}).values())
    try:
        executor.shutdown(wait=False, cancel_futures=True)
    except Exception:  # pragma: no cover (already broken)
        pass
    alive = _wait_exit(procs, grace)
    for p in alive:
        _signal(p, "terminate")
    alive = _wait_exit(alive, 1.0)
    for p in alive:
        _signal(p, "kill")
    _wait_exit(alive, 1.0)


def _signal(p, how: str) -> None:
    try:
        getattr(p, how)()
    except (OSError, ValueError, AttributeError):
        pass


def _is_alive(p) -> bool:
    try:
        return p.is_alive()
    except (ValueError, AssertionError):  # closed, or not our child
        return False


def _wait_exit(procs, timeout: float) -> list:
    """Wait up to ``timeout`` s for ``procs`` to exit; return those still alive."""
    from multiprocessing.connection import wait

    deadline = time.monotonic() + timeout
    alive = [p for p in procs if _is_alive(p)]
    while alive:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        try:
            wait([p.sentinel for p in alive], timeout=min(left, 0.05))
        except (OSError, ValueError):
            time.sleep(min(left, 0.05))
        alive = [p for p in alive if _is_alive(p)]
    return alive
