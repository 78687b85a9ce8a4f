"""A rosbag2 SQLite file (.db3) cut short or damaged, read from its whole pages."""

from __future__ import annotations

import contextlib
import functools
import mmap
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
)

from audit.errors import IngestError
from audit.ingest.container import SQLITE_MAGIC
from audit.ingest.recover.chunks import RecoveredContainer, recover_mapped, release

#
# A cut .db3 file is a prefix of its pages, and SQLite refuses it ("database disk image is
# malformed") as soon as a query touches a missing page. The rows themselves are still in the
# pages before the cut: every table's leaf pages (type 0x0D) hold whole records. The small
# tables (topics, message_definitions) are read from their B-trees, whose pages come first;
# the messages are found by scanning every leaf page for records shaped like a messages row
# (rowid, topic_id, timestamp, data), since the interior pages that point at early leaves may
# lie after the cut. A message whose data overflows onto a page past the cut is lost.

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
    return recover_mapped(path, why, False, _scan_db3)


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
            release(buf, pages.start(page - 4096), pages.start(page))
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
