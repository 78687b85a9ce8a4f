"""What one message and one topic may demand of the reader, checked against the bytes present.

A log's embedded definitions are as hostile as its bytes: rosbags generates one line of decoder
source per element of a fixed array of strings or messages (`string[2147483647]` is two billion
lines, about 1 ms an element here) and allocates what a definition declares. So a type is
priced from its field definitions before rosbags generates anything for it, and every message
is weighed before it is decoded. The limits are documented in docs/log-contract.md.

What a whole log may cost in memory is `[ingest] max_memory_mb` (docs/config.md), watched
while the log is audited by `MemoryWatch`.
"""

from __future__ import annotations

import ctypes
import os
import resource
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

MAX_MESSAGE_BYTES = 64 << 20  # one message larger than this is skipped, with a warning
MAX_TOPIC_BYTES = 4 << 30  # a topic is read up to this many bytes, the rest cut with a warning
MAX_UNROLLED_ELEMENTS = 512  # fixed-array elements of strings or messages, over a type's tree

_PRIMITIVE_BYTES = {
    "bool": 1,
    "byte": 1,
    "char": 1,
    "int8": 1,
    "uint8": 1,
    "int16": 2,
    "uint16": 2,
    "int32": 4,
    "uint32": 4,
    "float32": 4,
    "int64": 8,
    "uint64": 8,
    "float64": 8,
    "string": 4,  # its length prefix
    "wstring": 4,
}
_BASE, _NAME, _ARRAY = 1, 2, 3  # rosbags' Nodetype values; 4 (SEQUENCE) costs its u32 prefix


@dataclass(frozen=True)
class Layout:
    """What a type's definition demands: the fewest bytes one message can have (alignment
    ignored, so a lower bound) and the array elements rosbags would unroll into code."""

    min_bytes: int
    unrolled: int


def layout(fielddefs: Any, typename: str) -> Layout:
    """The `Layout` of `typename` in a typestore's `fielddefs`, without unrolling anything
    (a recursive or undefined type counts as empty: rosbags reports those itself)."""
    sizes: dict[str, int] = {}
    unrolled: dict[str, int] = {}

    def node(desc: Any, in_type: str) -> int:
        kind = int(desc[0])
        if kind == _BASE:
            return _PRIMITIVE_BYTES.get(str(desc[1][0]), 0)
        if kind == _NAME:
            return message(str(desc[1]))
        if kind == _ARRAY:
            sub, count = desc[1]
            if int(sub[0]) == _NAME or (
                int(sub[0]) == _BASE and sub[1][0] in ("string", "wstring")
            ):
                unrolled[in_type] = unrolled.get(in_type, 0) + int(count)
            return int(count) * node(sub, in_type)
        return 4  # a sequence: its length prefix; it may be empty

    def message(name: str) -> int:
        if name in sizes:
            return sizes[name]
        sizes[name] = 0  # while it is walked: a cycle adds nothing
        defs = fielddefs.get(name)
        fields = defs[1] if defs is not None else []
        sizes[name] = sum(node(desc, name) for _, desc in fields)
        return sizes[name]

    return Layout(message(typename), sum(unrolled.values()))


def refusal(fielddefs: Any, typename: str) -> tuple[Layout, str]:
    """The type's `Layout` and why no message of it is decoded ("" when it may be)."""
    shape = layout(fielddefs, typename)
    if shape.unrolled > MAX_UNROLLED_ELEMENTS:
        return shape, (
            f"type {typename} declares {shape.unrolled} fixed-array elements of strings or "
            f"messages (limit {MAX_UNROLLED_ELEMENTS}); not decoded"
        )
    if shape.min_bytes > MAX_MESSAGE_BYTES:
        return shape, (
            f"type {typename} declares at least {shape.min_bytes} bytes a message, over the "
            f"message limit of {MAX_MESSAGE_BYTES >> 20} MiB; not decoded"
        )
    return shape, ""


# --- what one log's audit may add to the process's memory ----------------------------------

MEMORY_POLL_S = 0.05  # how often the watch looks at the process's resident memory


class OverBudget(BaseException):
    """Raised in the auditing thread when its log went over its memory budget. Not an
    Exception: on its way out it passes the `except Exception` that make one broken topic or
    a failed fallback cost only that part of the log, since the whole log has to go."""


def anonymous_bytes() -> int | None:
    """The process's resident anonymous memory (what it allocated, not the file pages it
    maps: a mapped log's pages are the page cache's), or its peak resident memory where
    there is no /proc; None where neither can be read."""
    try:
        with open("/proc/self/statm", "rb") as f:
            fields = f.read().split()
        return (int(fields[1]) - int(fields[2])) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        pass
    try:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    except (OSError, ValueError):
        return None
    return int(peak) * (1 if sys.platform == "darwin" else 1024)


def _raise_in(thread_id: int, exc: type[BaseException] | None) -> None:
    ctypes.pythonapi.PyThreadState_SetAsyncExc(
        ctypes.c_ulong(thread_id), ctypes.py_object(exc) if exc is not None else None
    )


class MemoryWatch:
    """`with MemoryWatch(log, max_mb):` around one log's audit, in the thread that audits it.

    A thread reads the process's memory every MEMORY_POLL_S; once it is more than `max_mb`
    above what it was at the start, it raises `OverBudget` in the auditing thread (at its
    next Python instruction: a C call in progress ends first) and stops watching. The
    exception unwinds the log as Ctrl-C would (temporaries go, pyDatalog's per-window state
    is built afresh for the next log), and leaving the `with` raises `OverBudget` again where
    the firing was swallowed or landed late; `error()` is then the log's one line. It fires at
    most once, and never after the `with` has ended. `max_mb` 0 watches nothing. The forked
    `--workers` processes are not counted: a reasoning window's memory is bounded by
    `frames_per_kb`, not by the log.
    """

    def __init__(self, log: Path, max_mb: int, poll_s: float = MEMORY_POLL_S) -> None:
        self.log = log
        self.max_mb = max_mb
        self.poll_s = poll_s
        self.fired = False
        self.peak_mb = 0.0  # the most above the start the watch saw
        self._armed = False
        self._done = True
        self._target = 0
        self._start = 0
        self._limit = 0

    def error(self) -> str:
        return (
            f"{self.log}: the log's audit took more than {self.max_mb} MB of memory "
            f"([ingest] max_memory_mb); not audited. Raise max_memory_mb in the config "
            f"to audit it, or check the log for what it declares"
        )

    def __enter__(self) -> MemoryWatch:
        start = anonymous_bytes() if self.max_mb > 0 else None
        if start is None:
            return self
        self._start = start
        self._limit = start + (self.max_mb << 20)
        self._target = threading.get_ident()
        self._armed, self._done = True, False
        threading.Thread(target=self._watch, name="memory-watch", daemon=True).start()
        return self

    def _watch(self) -> None:
        try:
            while self._armed:
                now = anonymous_bytes()
                if now is not None:
                    self.peak_mb = max(self.peak_mb, (now - self._start) / (1 << 20))
                    if now > self._limit and self._armed:
                        self.fired = True
                        _raise_in(self._target, OverBudget)
                        return
                time.sleep(self.poll_s)
        finally:
            self._done = True

    def _disarm(self) -> None:
        try:
            self._armed = False
            while not self._done:  # a firing decided just before the flag fell lands now
                time.sleep(self.poll_s / 10)
            _raise_in(self._target, None)  # one still pending is dropped
        except OverBudget:  # it landed here; it fires only once, so this cannot recur
            self._disarm()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> Literal[False]:
        if self._target:
            self._disarm()
        if self.fired and not (
            exc_type is not None and issubclass(exc_type, KeyboardInterrupt)
        ):  # a stop of the run wins over the log's failure
            raise OverBudget
        return False
