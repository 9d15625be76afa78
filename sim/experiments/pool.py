"""A process pool whose workers never outlive the process that started them.

``concurrent.futures.ProcessPoolExecutor`` leaves its workers blocked forever on the call queue when the parent
is killed (SIGKILL, or SIGTERM without cleanup): every worker holds the queue's write end, so none sees EOF. Here
each worker, in its initializer,

- asks Linux to send it SIGKILL when its parent dies (``prctl(PR_SET_PDEATHSIG)`` through ctypes),
- starts a daemon watchdog thread that exits the process once the parent is gone (the portable fallback, and a
  guard for the race where the parent died before the prctl call),
- ignores SIGINT (a terminal's Ctrl-C reaches the whole process group: the parent decides, the workers do not
  print tracebacks) and restores the default SIGTERM action (a forked worker would inherit the parent's handler).

On any exception in the parent (KeyboardInterrupt, SIGTERM as ``Terminated``, an error) :func:`worker_pool`
cancels what has not started and terminates the workers, instead of waiting for the running cases to end.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor

#: prctl option: signal sent to this process when its parent thread exits (linux/prctl.h)
PR_SET_PDEATHSIG = 1
#: how often the watchdog checks the parent [s]; bounds how long an orphan lives where prctl is unavailable
WATCHDOG_PERIOD_S = 0.2
#: how long terminated workers get before SIGKILL [s]
TERMINATE_GRACE_S = 2.0


def _set_parent_death_signal() -> bool:
    """Linux only: SIGKILL this process when its parent exits. False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return int(libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def _parent_gone(parent_pid: int) -> bool:
    """True once ``parent_pid`` is no longer this process's parent (re-parented to init or a subreaper)."""
    return os.getppid() != parent_pid


def _watchdog(parent_pid: int) -> None:
    while not _parent_gone(parent_pid):
        time.sleep(WATCHDOG_PERIOD_S)
    os._exit(1)  # no cleanup: the parent that would collect our results is gone


def init_worker(parent_pid: int) -> None:
    """Worker initializer: die with the parent, leave interrupts to the parent (see module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _set_parent_death_signal()
    if _parent_gone(parent_pid):  # the parent died before prctl took effect
        os._exit(1)
    threading.Thread(target=_watchdog, args=(parent_pid,), name="parent-watchdog", daemon=True).start()


def terminate_workers(pool: ProcessPoolExecutor) -> None:
    """Cancel queued work and end the workers now: SIGTERM, then SIGKILL after :data:`TERMINATE_GRACE_S`."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + TERMINATE_GRACE_S
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(1.0)


@contextlib.contextmanager
def worker_pool(jobs: int) -> Iterator[ProcessPoolExecutor]:
    """A ``ProcessPoolExecutor`` of ``jobs`` workers that die with this process and are terminated on error.

    On normal exit the pool is shut down as usual (waiting for submitted work); on any exception, including
    KeyboardInterrupt and SIGTERM, the workers are terminated before the exception propagates.
    """
    pool = ProcessPoolExecutor(max_workers=jobs, initializer=init_worker, initargs=(os.getpid(),))
    try:
        yield pool
    except BaseException:
        terminate_workers(pool)
        raise
    pool.shutdown(wait=True)
