"""Ctrl-C and SIGTERM end a run the same way.

A scheduler that stops a nightly job past its time sends SIGTERM; Python's default for it ends
the process on the spot, with no run summary and a report folder's temp copy left behind.
`install` turns it into the KeyboardInterrupt that Ctrl-C raises, so both unwind: report
writers remove their temp folders, the run writes `run-summary.json` with the logs finished
before it, and the CLI exits with 128 + the signal's number (130 for Ctrl-C, 143 for SIGTERM).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import TypeVar

T = TypeVar("T")

_received = signal.SIGINT


def _on_term(signum: int, frame: FrameType | None) -> None:
    global _received
    _received = signal.Signals(signum)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one must not cut the cleanup
    raise KeyboardInterrupt


def install() -> Callable[[], None]:
    """Make SIGTERM raise KeyboardInterrupt in this process (the CLI; --jobs workers have
    `install_worker`, forked reasoning workers `datalog.reason._worker_signals`).
    Returns what puts the previous handler back (the CLI called in-process, from tests).
    Off the main thread, where signals cannot be handled, it changes nothing."""
    global _received
    _received = signal.SIGINT
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = signal.signal(signal.SIGTERM, _on_term)

    def restore() -> None:
        signal.signal(signal.SIGTERM, previous)

    return restore


_requested = False


def _on_deferred(signum: int, frame: FrameType | None) -> None:
    global _requested, _received
    if not _requested:
        _received = signal.Signals(signum)
    _requested = True


@contextmanager
def deferred() -> Iterator[None]:
    """Inside, SIGINT and SIGTERM only set a flag (`requested`). An exception raised by a
    handler can land between a lock's acquire and the `with` that releases it; in a loop that
    waits on a process pool's futures, that leaves a lock held which the pool's own thread
    then waits on forever. The loop polls `requested()` and stops itself at a safe point."""
    global _requested
    _requested = False
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, _on_deferred) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def requested() -> bool:
    """Whether a signal came inside `deferred`."""
    return _requested


def exit_code() -> int:
    return 128 + int(_received)


def describe() -> str:
    return "interrupted" if _received == signal.SIGINT else f"stopped by {_received.name}"


# --- in a --jobs worker ----------------------------------------------------------------------
# A worker must not die at a random point (a result half sent breaks the whole pool) nor start
# another log once told to stop. Its handler only raises inside a job, and only once; after
# that every job it is handed returns None at once.

_stopping = False
_in_job = False
_parent: int | None = None  # the run's process, whose death ends this worker
_orphaned = False

_PR_SET_PDEATHSIG = 1  # linux/prctl.h
ORPHAN_POLL_S = 1.0  # where there is no parent-death signal: how often the parent is looked for


def _on_worker_signal(signum: int, frame: FrameType | None) -> None:
    global _stopping, _received, _orphaned
    first = not _stopping
    _stopping = True
    _received = signal.Signals(signum)
    if _parent is not None and os.getppid() != _parent:
        # the run is gone (kill -9): nobody will send another job or read an answer, so the
        # worker unwinds the log it is on (its temp folder goes) and exits
        _orphaned = True
        if not _in_job:
            os._exit(128 + signum)
    if first and _in_job:
        raise KeyboardInterrupt


def install_worker(parent: int | None = None) -> None:
    """A worker's handler for SIGTERM (sent by the parent) and SIGINT (Ctrl-C, which reaches
    every process in the terminal's group). With `parent` (the run's pid) the worker also
    exits when that process dies: Linux sends it SIGTERM then (PR_SET_PDEATHSIG), elsewhere a
    thread looks for the parent every ORPHAN_POLL_S; a parent already gone ends it at once."""
    global _parent
    signal.signal(signal.SIGTERM, _on_worker_signal)
    signal.signal(signal.SIGINT, _on_worker_signal)
    if parent is None:
        return
    _parent = parent
    if not _ask_parent_death_signal():
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    if os.getppid() != parent:  # it died before the signal was asked for
        os._exit(128 + signal.SIGTERM)


def _ask_parent_death_signal() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (AttributeError, OSError):
        return False
    return bool(prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) == 0)


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(ORPHAN_POLL_S)
    os.kill(os.getpid(), signal.SIGTERM)


def run_stoppable(fn: Callable[[], T]) -> T | None:
    """`fn()` in a worker; None when the worker was told to stop before it or during it (the
    interrupt has unwound `fn`, and with it any temp folder a report writer had made)."""
    global _in_job
    if _stopping:
        return None
    _in_job = True
    try:
        return fn()
    except KeyboardInterrupt:
        return None
    finally:
        _in_job = False
        if _orphaned:
            os._exit(128 + int(_received))
