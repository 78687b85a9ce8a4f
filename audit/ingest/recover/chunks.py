"""What every recovered log shares: a container of messages left in the mapped file, whose
chunks are decompressed again when a topic is read (two at a time at most), and the chunk
loader (ROS1: none, bz2, lz4; MCAP: "", zstd, lz4)."""

from __future__ import annotations

import bz2
import contextlib
import heapq
import mmap
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from rosbags.interfaces import Connection

from audit.errors import IngestError
from audit.ingest.container import Container

Payload = bytes | tuple[int, int, int]  # the message, or (chunk, start, end) inside a chunk
_Buffer = bytes | mmap.mmap  # a decompressed chunk, or the file itself (unchunked records)
RELEASE_EVERY = 32 << 20  # bytes read between letting the kernel drop the mapped pages


class RecoveredContainer(Container):
    """Messages read from the front of a cut-off log. They stay in the file (mapped, not
    read), and their chunks are decompressed again when a topic is read, two at a time at
    most."""

    def __init__(self, path: Path, ros1: bool) -> None:
        super().__init__(path, ros1)
        self._conns: list[Connection] = []
        self._messages: dict[int, list[tuple[int, Payload]]] = {}  # connection id -> messages
        self._chunks: list[Callable[[], _Buffer]] = []  # how to get each chunk's records again
        self._cache: dict[int, _Buffer] = {}
        self._closers: list[Callable[[], None]] = []
        self._map: mmap.mmap | None = None  # the file, mapped

    def connections(self) -> list[Connection]:
        return self._conns

    def raw(self, conns: list[Connection]) -> Iterator[tuple[Connection, int, bytes]]:
        def stream(i: int, conn: Connection) -> Iterator[tuple[int, int, Connection, Payload]]:
            for ns, payload in self._messages.get(conn.id, ()):
                yield ns, i, conn, payload

        # a function per stream: a generator expression here would see only the last `i, c`
        streams = [stream(i, c) for i, c in enumerate(conns)]
        read = 0
        try:
            for ns, _i, conn, payload in heapq.merge(*streams, key=lambda m: (m[0], m[1])):
                data = self._resolve(payload)
                read += len(data)
                if read > RELEASE_EVERY and self._map is not None:
                    release(self._map)  # the pages read so far may go (RSS stays flat)
                    read = 0
                yield conn, ns, data
        finally:
            if self._map is not None:
                release(self._map)

    def close(self) -> None:
        self._cache.clear()
        self._map = None
        for close in reversed(self._closers):
            with contextlib.suppress(Exception):
                close()
        self._closers.clear()

    def _resolve(self, payload: Payload) -> bytes:
        if isinstance(payload, bytes):
            return payload
        idx, start, end = payload
        return self._chunk(idx)[start:end]

    def _chunk(self, idx: int) -> _Buffer:
        if idx not in self._cache:
            if len(self._cache) >= 2:  # messages come in time order, and so do chunks
                self._cache.pop(next(iter(self._cache)))
            self._cache[idx] = self._chunks[idx]()
        return self._cache[idx]

    def _add_message(self, conn_id: int, ns: int, payload: Payload) -> None:
        self._messages.setdefault(conn_id, []).append((ns, payload))

    def _finish(self, what: str) -> RecoveredContainer:
        """Counts, time order, and the note that says what was recovered; or an error line."""
        known = {c.id for c in self._conns}
        count = {cid: len(msgs) for cid, msgs in self._messages.items() if cid in known}
        if not sum(count.values()):
            raise IngestError(f"{self.path}: {what}, and no message could be recovered from it")
        for msgs in self._messages.values():
            msgs.sort(key=lambda m: m[0])
        self._conns = [c._replace(msgcount=count.get(c.id, 0)) for c in self._conns]
        stamps = [m[0] for msgs in self._messages.values() for m in msgs]
        span = (max(stamps) - min(stamps)) / 1e9
        self.notes.append(
            f"{self.path}: {what}: the recording was cut off (or damaged); read "
            f"{sum(count.values())} messages ({span:.1f} s) from the front of the file, and "
            "whatever came after the cut is missing"
        )
        return self


def load_chunk(buf: Any, compression: bytes, start: int, end: int | None) -> bytes:
    """A chunk's records (ROS1: none, bz2, lz4; MCAP: "", zstd, lz4). With `end` None, the
    chunk the cut fell inside: as much of it as decompresses (a streaming decompressor stops
    where the data does), nothing where not even that."""
    data = buf[start:end]
    try:
        if compression == b"bz2":
            return bz2.BZ2Decompressor().decompress(data)
        if compression == b"lz4":
            import lz4.frame  # rosbags' and mcap's own dependency

            return bytes(lz4.frame.LZ4FrameDecompressor().decompress(data))
        if compression == b"zstd":
            import zstandard

            return bytes(zstandard.ZstdDecompressor().decompressobj().decompress(data))
    except Exception:
        if end is not None:
            raise
        return b""
    if compression in (b"none", b""):
        return bytes(data)
    raise ValueError(f"unknown chunk compression {compression.decode('ascii', 'replace')}")


def recover_mapped(
    path: Path, why: str, ros1: bool, scan: Callable[[RecoveredContainer, mmap.mmap], None]
) -> RecoveredContainer:
    """Map the file, let `scan` index its messages, and say what was recovered."""
    out = RecoveredContainer(path, ros1=ros1)
    fh = path.open("rb")
    out._closers.append(fh.close)
    try:
        buf = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    except (OSError, ValueError) as err:  # an empty file cannot be mapped
        out.close()
        raise IngestError(f"{path}: {why}, and it cannot be mapped ({err})") from err
    out._closers.append(buf.close)
    out._map = buf
    try:
        scan(out, buf)
        out._cache.clear()
        release(buf)
        return out._finish(why)
    except BaseException:
        out.close()
        raise


def release(buf: mmap.mmap, start: int = 0, end: int | None = None) -> None:
    """Let the kernel drop the file's pages that a scan mapped in (they are read again when a
    topic needs them): a scan touches the whole file, which would otherwise count as memory
    held until the log is closed."""
    if not hasattr(mmap, "MADV_DONTNEED"):
        return
    page = mmap.PAGESIZE
    start -= start % page
    end = len(buf) if end is None else min(end, len(buf))
    if end > start:
        with contextlib.suppress(OSError, ValueError):
            buf.madvise(mmap.MADV_DONTNEED, start, end - start)
