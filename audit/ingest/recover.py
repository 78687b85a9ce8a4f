"""Recovery of logs whose recording was cut off: a ROS1 bag without its index, an MCAP file
without its footer, a rosbag2 SQLite file without its last pages.

A recorder that crashes or loses power leaves the file's end unwritten: ROS1 `rosbag record`
writes the index (connection and chunk records after the last chunk) only when it closes, and
an MCAP writer its summary and footer. rosbags refuses both files ("Bag index looks damaged",
"File end magic is invalid"), so the whole drive would be lost for want of its last seconds.
Both formats can be read from the front instead: a ROS1 bag's chunks carry the connection
records of the connections first seen in them, and an MCAP file's records come in order. This
module scans them that way, keeps every record before the cut, and hands the messages out like
any other container; the log's warnings say how much was read and that the tail is missing.
A `.db3` file cut short (a copy that stopped, a full disk) is read from its whole pages (the
section at the end of this module says how).

Messages stay in the file (memory-mapped): the scan keeps where each one is, and reading a
topic decompresses its chunks again, two at a time at most.
This module, `formats.py`, `read.py` and `fastobjects.py` are the only readers of log files.
"""

from __future__ import annotations

import bz2
import contextlib
import functools
import heapq
import mmap
import struct
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag1,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
)

from audit.errors import IngestError
from audit.ingest.formats import Container

ROS1_MAGIC = b"#ROSBAG V2.0\n"
_OP_MSG, _OP_BAG_HEADER, _OP_INDEX, _OP_CHUNK, _OP_CHUNK_INFO, _OP_CONN = 2, 3, 4, 5, 6, 7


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
                    _release(self._map)  # the pages read so far may go (RSS stays flat)
                    read = 0
                yield conn, ns, data
        finally:
            if self._map is not None:
                _release(self._map)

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


# --- ROS1 ------------------------------------------------------------------------------------


def _fields(buf: bytes) -> dict[str, bytes]:
    """A ROS1 record header: length-prefixed `name=value` fields."""
    out: dict[str, bytes] = {}
    pos = 0
    while pos + 4 <= len(buf):
        (n,) = struct.unpack_from("<I", buf, pos)
        field = buf[pos + 4 : pos + 4 + n]
        if len(field) < n or b"=" not in field:
            raise ValueError("malformed record header")
        name, value = field.split(b"=", 1)
        out[name.decode("ascii", "replace")] = value
        pos += 4 + n
    return out


def _records_at(buf: Any, pos: int = 0) -> Iterator[tuple[dict[str, bytes], int, int]]:
    """(header fields, data start, data end) of each record from `pos`. The last one may be
    cut (end past the buffer); one whose header is cut ends the walk. `buf`: bytes or a
    memory map."""
    while pos + 4 <= len(buf):
        (hlen,) = struct.unpack_from("<I", buf, pos)
        if pos + 8 + hlen > len(buf):
            return
        header = _fields(buf[pos + 4 : pos + 4 + hlen])
        (dlen,) = struct.unpack_from("<I", buf, pos + 4 + hlen)
        start = pos + 8 + hlen
        yield header, start, start + dlen
        pos = start + dlen


def _ros1_type(name: str) -> str:
    """`pkg/Type` as rosbags names it: `pkg/msg/Type`."""
    pkg, _, rest = name.partition("/")
    return name if "/msg/" in name or not rest else f"{pkg}/msg/{rest}"


def _load_chunk(buf: Any, compression: bytes, start: int, end: int | None) -> bytes:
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


def _recover(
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
        _release(buf)
        return out._finish(why)
    except BaseException:
        out.close()
        raise


def _release(buf: mmap.mmap, start: int = 0, end: int | None = None) -> None:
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


def recover_ros1(path: Path, why: str) -> RecoveredContainer:
    """Scan a ROS1 bag whose index is missing or damaged from its first chunk on."""
    return _recover(path, why, True, functools.partial(_scan_ros1, why=why))


def _scan_ros1(out: RecoveredContainer, buf: mmap.mmap, why: str) -> None:
    if buf[: len(ROS1_MAGIC)] != ROS1_MAGIC:
        raise IngestError(f"{out.path}: {why}, and it is not a ROS1 bag (no #ROSBAG V2.0 line)")
    seen: set[int] = set()

    def connection(header: dict[str, bytes], data: bytes) -> None:
        cid = struct.unpack("<I", header["conn"])[0]
        if cid in seen:
            return
        seen.add(cid)
        info = _fields(data)
        latching = info.get("latching")
        out._conns.append(
            Connection(
                id=cid,
                topic=header.get("topic", info.get("topic", b"")).decode(),
                msgtype=_ros1_type(info["type"].decode()),
                msgdef=MessageDefinition(
                    MessageDefinitionFormat.MSG, info.get("message_definition", b"").decode()
                ),
                digest=info.get("md5sum", b"").decode(),
                msgcount=0,
                ext=ConnectionExtRosbag1(
                    callerid=info["callerid"].decode() if "callerid" in info else None,
                    latching=int(latching.decode()) if latching else None,
                ),
                owner=out,
            )
        )

    def stamp(header: dict[str, bytes]) -> tuple[int, int]:
        sec, nsec = struct.unpack("<II", header["time"])
        return struct.unpack("<I", header["conn"])[0], sec * 10**9 + nsec

    def chunk(load: Callable[[], bytes]) -> None:
        """Index the records of one chunk; its messages stay where they are."""
        idx = len(out._chunks)
        out._chunks.append(load)
        with contextlib.suppress(Exception):  # a damaged record ends its chunk, not the scan
            inner = out._chunk(idx)
            for header, start, end in _records_at(inner):
                if end > len(inner):
                    break  # the cut
                op = header.get("op", b"\0")[0]
                if op == _OP_CONN:
                    connection(header, inner[start:end])
                elif op == _OP_MSG:
                    conn_id, ns = stamp(header)
                    out._add_message(conn_id, ns, (idx, start, end))

    try:
        for header, start, end in _records_at(buf, len(ROS1_MAGIC)):
            op = header.get("op", b"\0")[0]
            if op == _OP_CHUNK:
                compression = header.get("compression", b"none")
                if compression not in _COMPRESSIONS:
                    continue  # a damaged chunk header: what follows it may still read
                if end > len(buf):  # the chunk the cut fell inside: its whole records read
                    chunk(functools.partial(_load_chunk, buf, compression, start, None))
                else:
                    chunk(functools.partial(_load_chunk, buf, compression, start, end))
            elif end > len(buf):
                break  # the cut
            elif op == _OP_CONN:  # unchunked bags
                with contextlib.suppress(Exception):
                    connection(header, buf[start:end])
            elif op == _OP_MSG:
                with contextlib.suppress(Exception):
                    conn_id, ns = stamp(header)
                    out._add_message(conn_id, ns, buf[start:end])
    except Exception:  # a damaged record between chunks: keep what came before it
        pass


_COMPRESSIONS = (b"none", b"bz2", b"lz4")


# --- MCAP ------------------------------------------------------------------------------------


def recover_mcap(path: Path, why: str) -> RecoveredContainer:
    """Read an MCAP file record by record from the front (no summary or footer needed), then
    the front of the chunk the cut fell inside. Messages stay in the file (mapped): the scan
    keeps where each one is, and reading a topic decompresses its chunks again."""
    return _recover(path, why, False, _scan_mcap)


_MCAP_MAGIC = b"\x89MCAP0\r\n"
_MCAP_MAGIC_LEN = len(_MCAP_MAGIC)
_MCAP_OP_SCHEMA, _MCAP_OP_CHANNEL, _MCAP_OP_MESSAGE, _MCAP_OP_CHUNK = 0x03, 0x04, 0x05, 0x06
_MCAP_COMPRESSIONS = (b"", b"zstd", b"lz4")


class _Reader:
    """Little-endian fields of one MCAP record, read in order."""

    def __init__(self, buf: Any, pos: int, end: int) -> None:
        self.buf, self.pos, self.end = buf, pos, end

    def int(self, fmt: str) -> int:
        size = struct.calcsize(fmt)
        if self.pos + size > self.end:
            raise ValueError("record too short")
        (value,) = struct.unpack_from(fmt, self.buf, self.pos)
        self.pos += size
        return int(value)

    def blob(self, fmt: str = "<I") -> bytes:
        n = self.int(fmt)
        if self.pos + n > self.end:
            raise ValueError("record too short")
        data = bytes(self.buf[self.pos : self.pos + n])
        self.pos += n
        return data

    def text(self) -> str:
        return self.blob().decode()


def _mcap_records(buf: Any, pos: int, end: int) -> Iterator[tuple[int, int, int]]:
    """(opcode, body start, body end) of each record (opcode u8, length u64, body); the last
    one may be cut (body end past `end`)."""
    while pos + 9 <= end:
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        start = pos + 9
        yield op, start, start + length
        pos = start + length


def _scan_mcap(out: RecoveredContainer, buf: mmap.mmap) -> None:
    if buf[:_MCAP_MAGIC_LEN] != _MCAP_MAGIC:
        return  # not an MCAP file: nothing is recovered, and the reader's own error stands
    schemas: dict[int, tuple[str, str, bytes]] = {}  # id -> (name, encoding, data)
    seen: set[int] = set()

    def record(inner: Any, idx: int, op: int, start: int, end: int) -> None:
        r = _Reader(inner, start, end)
        if op == _MCAP_OP_SCHEMA:
            sid = r.int("<H")
            schemas[sid] = (r.text(), r.text(), r.blob())
        elif op == _MCAP_OP_CHANNEL:
            cid, sid = r.int("<H"), r.int("<H")
            topic, encoding = r.text(), r.text()
            if cid not in seen and sid in schemas:
                conn = _mcap_connection(cid, topic, encoding, schemas[sid], out)
                if conn is not None:
                    seen.add(cid)
                    out._conns.append(conn)
        elif op == _MCAP_OP_MESSAGE:
            cid, _seq, log_time = r.int("<H"), r.int("<I"), r.int("<Q")
            r.int("<Q")  # publish time
            out._add_message(cid, log_time, (idx, r.pos, end))

    def chunk(load: Callable[[], Any]) -> None:
        """Index the records of one chunk; its messages stay where they are."""
        idx = len(out._chunks)
        out._chunks.append(load)
        with contextlib.suppress(Exception):  # a damaged record ends its chunk, not the scan
            inner = out._chunk(idx)
            for op, start, end in _mcap_records(inner, 0, len(inner)):
                if end > len(inner):
                    break  # the cut
                record(inner, idx, op, start, end)

    whole = len(out._chunks)
    out._chunks.append(lambda: buf)  # unchunked messages are read from the file itself
    with contextlib.suppress(Exception):  # a damaged record between chunks: keep what came before
        for op, start, end in _mcap_records(buf, _MCAP_MAGIC_LEN, len(buf)):
            if op == _MCAP_OP_CHUNK:
                r = _Reader(buf, start + 28, min(end, len(buf)))  # after times, size and crc
                compression = r.blob()
                if compression not in _MCAP_COMPRESSIONS:
                    continue  # nothing here could read it; what follows may still read
                r.int("<Q")  # the length of its records, which run to the record's end
                if end <= len(buf):
                    chunk(functools.partial(_load_chunk, buf, compression, r.pos, end))
                else:  # the chunk the cut fell inside: its whole records read
                    chunk(functools.partial(_load_chunk, buf, compression, r.pos, None))
            elif end > len(buf):
                break  # the cut
            else:
                with contextlib.suppress(Exception):
                    record(buf, whole, op, start, end)


def _mcap_connection(
    cid: int, topic: str, encoding: str, schema: tuple[str, str, bytes], owner: object
) -> Connection | None:
    name, schema_encoding, data = schema
    if encoding != "cdr":
        return None  # not a ROS 2 topic: nothing here could decode it
    fmt = {"ros2msg": MessageDefinitionFormat.MSG, "ros2idl": MessageDefinitionFormat.IDL}.get(
        schema_encoding, MessageDefinitionFormat.NONE
    )
    return Connection(
        id=cid,
        topic=topic,
        msgtype=name,
        msgdef=MessageDefinition(fmt, data.decode() if fmt != MessageDefinitionFormat.NONE else ""),
        digest="",
        msgcount=0,
        ext=ConnectionExtRosbag2(serialization_format="cdr", offered_qos_profiles=[]),
        owner=owner,
    )


# --- rosbag2 SQLite (.db3) -------------------------------------------------------------------
#
# A cut .db3 file is a prefix of its pages, and SQLite refuses it ("database disk image is
# malformed") as soon as a query touches a missing page. The rows themselves are still in the
# pages before the cut: every table's leaf pages (type 0x0D) hold whole records. The small
# tables (topics, message_definitions) are read from their B-trees, whose pages come first;
# the messages are found by scanning every leaf page for records shaped like a messages row
# (rowid, topic_id, timestamp, data), since the interior pages that point at early leaves may
# lie after the cut. A message whose data overflows onto a page past the cut is lost.

SQLITE_MAGIC = b"SQLite format 3\x00"
_LEAF_TABLE, _INTERIOR_TABLE = 0x0D, 0x05


class _Pages:
    """The whole pages of a (cut) SQLite file, and its records."""

    def __init__(self, buf: Any) -> None:
        (size,) = struct.unpack_from(">H", buf, 16)
        self.buf = buf
        self.size = 65536 if size == 1 else size
        if self.size < 512 or self.size & (self.size - 1):
            raise ValueError(f"bad page size {self.size}")
        self.usable: int = self.size - int(buf[20])
        self.count = len(buf) // self.size  # a page the cut fell inside is not whole

    def start(self, page: int) -> int:
        """Where page `page` (1-based) begins in the file; its header follows the file's on
        page 1."""
        return (page - 1) * self.size

    def header_at(self, page: int) -> int:
        return self.start(page) + (100 if page == 1 else 0)

    def kind(self, page: int) -> int:
        return int(self.buf[self.header_at(page)])

    def cells(self, page: int) -> Iterator[int]:
        """The file offsets of the cells of a B-tree page."""
        h = self.header_at(page)
        (n,) = struct.unpack_from(">H", self.buf, h + 3)
        ptrs = h + (12 if self.kind(page) == _INTERIOR_TABLE else 8)
        base = self.start(page)
        for i in range(n):
            (off,) = struct.unpack_from(">H", self.buf, ptrs + 2 * i)
            yield base + off

    def table_rows(self, root: int) -> Iterator[tuple[int, list[Any]]]:
        """(rowid, values) of a table's B-tree from `root`, skipping the pages past the cut."""
        stack, seen = [root], set()
        while stack:
            page = stack.pop()
            if not 1 <= page <= self.count or page in seen:
                continue
            seen.add(page)
            kind = self.kind(page)
            if kind == _INTERIOR_TABLE:
                h = self.header_at(page)
                (right,) = struct.unpack_from(">I", self.buf, h + 8)
                children = [struct.unpack_from(">I", self.buf, c)[0] for c in self.cells(page)]
                stack.extend(reversed([*children, right]))
            elif kind == _LEAF_TABLE:
                for cell in self.cells(page):
                    row = self.record(cell)
                    if row is not None:
                        yield row[0], self.values(row[1])

    def record(self, cell: int) -> tuple[int, bytes | tuple[int, int]] | None:
        """(rowid, payload) of a table leaf cell: the payload's bytes, or where they lie in the
        file (start, end) when they all lie on the page. None when it overflows past the cut."""
        size, pos = _varint(self.buf, cell)
        rowid, pos = _varint(self.buf, pos)
        if size > len(self.buf):
            return None  # a damaged cell: no payload is larger than the file
        local = self._local(size)
        if local >= size:
            return rowid, (pos, pos + size)
        parts = [bytes(self.buf[pos : pos + local])]
        (page,) = struct.unpack_from(">I", self.buf, pos + local)
        left = size - local
        while left > 0:
            if not 1 <= page <= self.count:
                return None  # the cut
            at = self.start(page)
            take = min(left, self.usable - 4)
            parts.append(bytes(self.buf[at + 4 : at + 4 + take]))
            left -= take
            (page,) = struct.unpack_from(">I", self.buf, at)
        return rowid, b"".join(parts)

    def _local(self, size: int) -> int:
        """How much of a payload of `size` bytes a table leaf cell keeps on its page."""
        u = self.usable
        x = u - 35
        if size <= x:
            return size
        m = ((u - 12) * 32 // 255) - 23
        k = m + (size - m) % (u - 4)
        return k if k <= x else m

    def payload(self, ref: bytes | tuple[int, int]) -> bytes:
        return ref if isinstance(ref, bytes) else bytes(self.buf[ref[0] : ref[1]])

    def values(self, ref: bytes | tuple[int, int]) -> list[Any]:
        return [v for v, _ in _record_values(self.payload(ref))]


def _varint(buf: Any, pos: int) -> tuple[int, int]:
    """An SQLite varint at `pos`: (value, position after it)."""
    value = 0
    for i in range(9):
        b = buf[pos + i]
        if i == 8:
            return (value << 8) | b, pos + 9
        value = (value << 7) | (b & 0x7F)
        if b < 0x80:
            return value, pos + i + 1
    raise AssertionError("unreachable")


def _record_values(data: bytes) -> list[tuple[Any, tuple[int, int]]]:
    """The values of an SQLite record, each with where it lies in `data` (start, end)."""
    hsize, types = _serial_types(data)
    out: list[tuple[Any, tuple[int, int]]] = []
    body = hsize
    for t in types:
        n = _serial_size(t)
        if body + n > len(data):
            raise ValueError("record cut short")
        raw = data[body : body + n]
        if t == 0:
            value: Any = None
        elif t in _INT_TYPES:
            value = _int_value(t, raw)
        elif t == 7:
            (value,) = struct.unpack(">d", raw)
        elif t >= 12 and t % 2 == 0:
            value = bytes(raw)
        elif t >= 13:
            value = raw.decode("utf-8", "replace")
        else:
            raise ValueError(f"reserved serial type {t}")
        out.append((value, (body, body + n)))
        body += n
    return out


def _serial_types(data: bytes, most: int | None = None) -> tuple[int, list[int]]:
    """An SQLite record's header: its size and the serial type of each value (at most
    `most` of them)."""
    hsize, pos = _varint(data, 0)
    types: list[int] = []
    while pos < hsize and (most is None or len(types) < most):
        t, pos = _varint(data, pos)
        types.append(t)
    return hsize, types


_INT_TYPES = (1, 2, 3, 4, 5, 6, 8, 9)  # 8 and 9: the integers 0 and 1, stored in no bytes


def _int_value(t: int, raw: bytes) -> int:
    return t - 8 if t in (8, 9) else int.from_bytes(raw, "big", signed=True)


def _serial_size(t: int) -> int:
    if t < 12:
        return (0, 1, 2, 3, 4, 6, 8, 8, 0, 0, 0, 0)[t]
    return (t - 12) // 2 if t % 2 == 0 else (t - 13) // 2


def _columns(sql: str) -> list[str]:
    """The column names of a CREATE TABLE statement (rosbag2's are plain)."""
    inner = sql[sql.index("(") + 1 : sql.rindex(")")]
    return [part.split()[0].strip('"`[]') for part in inner.split(",") if part.strip()]


def sqlite_pages_missing(path: Path) -> int:
    """How many pages the SQLite file's header counts beyond its end (0: none, or a header
    too old to count them)."""
    with path.open("rb") as fh:
        head = fh.read(100)
        size = fh.seek(0, 2)
    if len(head) < 100:
        return 0
    (page_size,) = struct.unpack_from(">H", head, 16)
    page_size = 65536 if page_size == 1 else page_size
    (change,) = struct.unpack_from(">I", head, 24)  # file change counter
    (pages,) = struct.unpack_from(">I", head, 28)  # the database's size in pages
    (valid_for,) = struct.unpack_from(">I", head, 92)  # the change the size is valid for
    if not page_size or valid_for != change:
        return 0  # the in-header size is not maintained: nothing to compare
    return max(0, int(pages) - size // int(page_size))


def recover_db3(path: Path, why: str) -> RecoveredContainer:
    """Read the rows of a cut or damaged rosbag2 SQLite file from its whole pages."""
    return _recover(path, why, False, _scan_db3)


def _scan_db3(out: RecoveredContainer, buf: mmap.mmap) -> None:
    if buf[: len(SQLITE_MAGIC)] != SQLITE_MAGIC or len(buf) < 100:
        return
    pages = _Pages(buf)
    tables: dict[str, tuple[int, list[str]]] = {}
    for _, row in pages.table_rows(1):  # sqlite_master: type, name, tbl_name, rootpage, sql
        if len(row) >= 5 and row[0] == "table" and isinstance(row[4], str):
            with contextlib.suppress(ValueError):
                tables[str(row[1])] = (int(row[3]), _columns(row[4]))

    def rows(name: str) -> list[dict[str, Any]]:
        root, cols = tables.get(name, (0, []))
        found = []
        with contextlib.suppress(Exception):  # a damaged page ends the table, not the scan
            for rowid, values in pages.table_rows(root):
                row = dict(zip(cols, values, strict=False))
                row["id"] = rowid if row.get("id") is None else row["id"]
                found.append(row)
        return found

    defs = {}
    for r in rows("message_definitions"):
        text = str(r.get("encoded_message_definition", ""))
        defs[str(r.get("topic_type"))] = (str(r.get("encoding", "")), text)
    for r in rows("topics"):
        encoding, text = defs.get(str(r.get("type")), ("", ""))
        fmt = {"ros2msg": MessageDefinitionFormat.MSG, "ros2idl": MessageDefinitionFormat.IDL}.get(
            encoding, MessageDefinitionFormat.NONE
        )
        out._conns.append(
            Connection(
                id=int(r["id"]),
                topic=str(r.get("name", "")),
                msgtype=str(r.get("type", "")),
                msgdef=MessageDefinition(fmt, text if fmt != MessageDefinitionFormat.NONE else ""),
                digest="",
                msgcount=0,
                ext=ConnectionExtRosbag2(
                    serialization_format=str(r.get("serialization_format", "cdr")),
                    offered_qos_profiles=[],
                ),
                owner=out,
            )
        )
    if not out._conns:
        return
    whole = len(out._chunks)
    out._chunks.append(lambda: buf)  # a message whose data lies on its page: read in place
    seen: set[int] = set()
    for page in range(2, pages.count + 1):
        if page % 4096 == 0:  # every 16 MB of 4 KB pages: what was scanned may go
            _release(buf, pages.start(page - 4096), pages.start(page))
        with contextlib.suppress(Exception):  # a damaged page costs its rows
            if pages.kind(page) != _LEAF_TABLE:
                continue
            for cell in pages.cells(page):
                _db3_message(out, pages, cell, whole, seen)


def _db3_message(
    out: RecoveredContainer, pages: _Pages, cell: int, whole: int, seen: set[int]
) -> None:
    """Index one leaf cell if it is a messages row: (NULL rowid, topic_id, timestamp, data)."""
    got = pages.record(cell)
    if got is None:
        return  # its data overflows past the cut
    rowid, ref = got
    if rowid in seen:
        return
    if isinstance(ref, tuple):
        head = bytes(pages.buf[ref[0] : min(ref[1], ref[0] + 64)])
        base = ref[0]
    else:
        head, base = ref[:64], 0
    hsize, types = _serial_types(head, most=5)
    ints = _INT_TYPES
    if len(types) != 4 or types[0] != 0 or types[1] not in ints or types[2] not in ints:
        return  # another table's row
    if types[3] < 12 or types[3] % 2:
        return  # its data is not a blob
    n1, n2 = _serial_size(types[1]), _serial_size(types[2])
    topic_id = _int_value(types[1], head[hsize : hsize + n1])
    stamp = _int_value(types[2], head[hsize + n1 : hsize + n1 + n2])
    start = hsize + n1 + n2
    end = start + _serial_size(types[3])
    seen.add(rowid)
    if isinstance(ref, tuple):
        if base + end > ref[1]:
            return
        out._add_message(topic_id, stamp, (whole, base + start, base + end))
    else:
        if end > len(ref):
            return
        idx = len(out._chunks)  # read again from its pages when the topic is read
        out._chunks.append(functools.partial(_overflowing_payload, pages, cell))
        out._add_message(topic_id, stamp, (idx, start, end))


def _overflowing_payload(pages: _Pages, cell: int) -> bytes:
    got = pages.record(cell)
    if got is None or not isinstance(got[1], bytes):
        raise IngestError("a recovered message's pages changed under the reader")
    return got[1]
