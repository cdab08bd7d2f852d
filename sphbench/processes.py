"""Worker processes that end when the process that started them dies.

A spawned worker of ``suite``, ``nightly``, ``converge --jobs`` or
``schemes`` would otherwise run on, orphaned, after a ``kill -9`` of its
parent (nothing is left to join or kill it).  :func:`end_with_parent` is
the first thing a worker runs: on Linux the kernel sends the worker SIGKILL
when its parent dies (``prctl(PR_SET_PDEATHSIG)``, which acts even while
the worker is inside the Fortran core); elsewhere a daemon thread polls the
parent's pid.  In both cases a parent that died before the call is caught by
comparing ``os.getppid()`` with the pid the parent passed.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import sys
import threading

#: prctl option of <linux/prctl.h>: signal sent to this process when its parent dies.
PR_SET_PDEATHSIG = 1
#: How often the fallback watcher looks at the parent, in seconds.
WATCH_INTERVAL_S = 0.5


def _set_parent_death_signal() -> bool:
    """Ask the kernel for SIGKILL at the parent's death; False where unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int) -> None:
    def watch():
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            threading.Event().wait(WATCH_INTERVAL_S)

    threading.Thread(target=watch, name="sphbench-parent-watch", daemon=True).start()


def end_with_parent(parent_pid: int) -> None:
    """Make this process end when ``parent_pid`` (its parent) dies."""
    if not _set_parent_death_signal():
        _watch_parent(parent_pid)
    # The parent may have died between the fork and the prctl call: the
    # kernel then reparented this process already, and no signal will come.
    if os.getppid() != parent_pid:
        os._exit(1)


def worker_context():
    """The start method of every worker pool: spawn, never fork.  libgomp is not
    fork-safe: a child forked from a process that has run an OpenMP parallel
    region waits forever at its own first one (its parent's thread team is
    copied, its threads are not).  Measured: ``converge --jobs 2`` inside a
    pytest worker that had stepped a simulation before hung in build_grid."""
    return multiprocessing.get_context("spawn")

