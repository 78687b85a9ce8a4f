"""An MCAP file without its summary or footer, read record by record from the front."""

from __future__ import annotations

import contextlib
import functools
import mmap
import struct
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
)

from audit.ingest.container import MCAP_MAGIC
from audit.ingest.recover.chunks import RecoveredContainer, load_chunk, recover_mapped


def recover_mcap(path: Path, why: str) -> RecoveredContainer:
    """Read an MCAP file record by record from the front (no summary or footer needed), then
    the front of the chunk the cut fell inside. Messages stay in the file (mapped): the scan
    keeps where each one is, and reading a topic decompresses its chunks again."""
    return recover_mapped(path, why, False, _scan_mcap)


_MCAP_MAGIC_LEN = len(MCAP_MAGIC)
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
    if buf[:_MCAP_MAGIC_LEN] != MCAP_MAGIC:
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
                    chunk(functools.partial(load_chunk, buf, compression, r.pos, end))
                else:  # the chunk the cut fell inside: its whole records read
                    chunk(functools.partial(load_chunk, buf, compression, r.pos, None))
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
