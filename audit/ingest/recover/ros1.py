"""A ROS1 bag without its index (the recorder never closed it), scanned from its first chunk
on: a bag's chunks carry the connection records of the connections first seen in them."""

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
    ConnectionExtRosbag1,
    MessageDefinition,
    MessageDefinitionFormat,
)

from audit.errors import IngestError
from audit.ingest.container import ROS1_MAGIC
from audit.ingest.recover.chunks import RecoveredContainer, load_chunk, recover_mapped

_OP_MSG, _OP_BAG_HEADER, _OP_INDEX, _OP_CHUNK, _OP_CHUNK_INFO, _OP_CONN = 2, 3, 4, 5, 6, 7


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


def recover_ros1(path: Path, why: str) -> RecoveredContainer:
    """Scan a ROS1 bag whose index is missing or damaged from its first chunk on."""
    return recover_mapped(path, why, True, functools.partial(_scan_ros1, why=why))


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
                    chunk(functools.partial(load_chunk, buf, compression, start, None))
                else:
                    chunk(functools.partial(load_chunk, buf, compression, start, end))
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
