"""Where every field of one serialized message lies, found once per layout, checked on many.

Walking a message with the log's own field definitions (ROS1 or little-endian CDR) gives a
`Template`: the offset and dtype of each primitive, and the offset and value of each string or
sequence length. Another message of the same type has the same layout exactly when it carries
the same lengths at the same offsets (by induction over the walk: each offset follows from the
lengths before it), so a batch of messages is checked against a template with a few numpy
comparisons and read with one gather per field. A template also keeps the bytes of every
string and accepts only messages whose strings are those bytes: rosbags refuses a string that
is not UTF-8 (or, in CDR, lacks its terminator), and the template's own strings are checked
the way rosbags checks them, so a message the template accepts is one rosbags would decode to
the same values.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

SIZES = {
    "bool": 1, "int8": 1, "uint8": 1, "byte": 1, "char": 1,
    "int16": 2, "uint16": 2,
    "int32": 4, "uint32": 4, "float32": 4,
    "int64": 8, "uint64": 8, "float64": 8,
}  # fmt: skip
DTYPES = {
    "bool": "u1", "int8": "i1", "uint8": "u1", "byte": "u1", "char": "u1",
    "int16": "<i2", "uint16": "<u2",
    "int32": "<i4", "uint32": "<u4", "float32": "<f4",
    "int64": "<i8", "uint64": "<u8", "float64": "<f8",
}  # fmt: skip
MAX_WALKED_ELEMENTS = 64  # a longer sequence or fixed array inside a template is not walked
CDR_SLACK = 3  # rosbags accepts up to 3 bytes after a CDR message's last field
CDR_LE = b"\x00\x01"  # little-endian CDR encapsulation; big-endian messages take the slow path


class Misfit(Exception):
    """This message (or this stretch of it) has no template: decode it with rosbags."""


@dataclass
class Template:
    """Offsets relative to the walk's start (`start` itself is 0)."""

    size: int = 0  # bytes from the start to the end of the walked value
    leaves: dict[str, tuple[int, str]] = field(default_factory=dict)  # path -> (offset, dtype)
    lengths: list[tuple[int, int]] = field(default_factory=list)  # (offset, u32 value)
    strings: list[tuple[int, bytes]] = field(default_factory=list)  # (offset, raw bytes)

    def matches(self, u8: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """Per start: the bytes there have this template's lengths and strings."""
        ok = np.ones(len(starts), dtype=bool)
        for offset, value in self.lengths:
            ok &= gather(u8, starts + offset, "<u4") == value
        for offset, content in self.strings:
            if content:
                got = u8[(starts + offset)[:, None] + np.arange(len(content))]
                ok &= (got == np.frombuffer(content, dtype=np.uint8)).all(axis=1)
        return ok

    def read(self, u8: np.ndarray, starts: np.ndarray, path: str) -> np.ndarray:
        offset, dtype = self.leaves[path]
        return gather(u8, starts + offset, dtype)


def gather(u8: np.ndarray, positions: np.ndarray, dtype: str) -> np.ndarray:
    """The value of `dtype` at each byte position of `u8` (unaligned reads)."""
    dt = np.dtype(dtype)
    if len(positions) == 0:
        return np.zeros(0, dtype=dt)
    idx = positions[:, None] + np.arange(dt.itemsize)
    return np.ascontiguousarray(u8[idx]).view(dt).reshape(-1)


class Walker:
    """Walks serialized bytes with a typestore's field definitions, recording a Template."""

    def __init__(self, fielddefs: Any, buf: bytes, ros1: bool) -> None:
        self.defs = fielddefs
        self.buf = buf
        self.ros1 = ros1

    def walk(self, typename: str, start: int) -> Template:
        out = Template()
        end = self.message(typename, start, "", out, start)
        out.size = end - start
        return out

    def align(self, pos: int, n: int) -> int:
        if self.ros1 or n <= 1:
            return pos
        rel = pos - 4  # CDR aligns relative to the end of the 4-byte encapsulation header
        return 4 + (rel + n - 1) // n * n

    def u32(self, pos: int) -> int:
        if pos < 0 or pos + 4 > len(self.buf):
            raise Misfit
        return int.from_bytes(self.buf[pos : pos + 4], "little")

    def message(self, typename: str, pos: int, prefix: str, out: Template, start: int) -> int:
        defs = self.defs.get(typename)
        if defs is None:
            raise Misfit
        for name, desc in defs[1]:
            pos = self.node(desc, pos, f"{prefix}{name}", out, start)
        return pos

    def node(self, desc: Any, pos: int, path: str, out: Template, start: int) -> int:
        kind = int(desc[0])
        if kind == 1:  # BASE
            return self.base(desc[1][0], pos, path, out, start)
        if kind == 2:  # NAME
            return self.message(desc[1], pos, f"{path}.", out, start)
        sub, count = desc[1]
        if kind == 4:  # SEQUENCE: a u32 length first (`count` is its bound, 0: none)
            pos = self.align(pos, 4)
            bound, count = int(count), self.u32(pos)
            if bound and count > bound:
                raise Misfit  # whether rosbags takes it is rosbags' call
            out.lengths.append((pos - start, count))
            pos += 4
        if count > MAX_WALKED_ELEMENTS:
            raise Misfit
        for i in range(count):
            pos = self.node(sub, pos, f"{path}[{i}]", out, start)
        return pos

    def base(self, typ: str, pos: int, path: str, out: Template, start: int) -> int:
        if typ == "string":
            pos = self.align(pos, 4)
            n = self.u32(pos)
            content = self.buf[pos + 4 : pos + 4 + n]
            if len(content) != n or not _decodes(content, self.ros1):
                raise Misfit
            out.lengths.append((pos - start, n))
            out.strings.append((pos + 4 - start, bytes(content)))
            return pos + 4 + n
        size = SIZES.get(typ)
        if size is None:
            raise Misfit
        pos = self.align(pos, size)
        if pos + size > len(self.buf):
            raise Misfit
        out.leaves[path] = (pos - start, DTYPES[typ])
        return pos + size


def _decodes(content: bytes, ros1: bool) -> bool:
    """The string is one rosbags decodes: UTF-8, and in CDR with its terminating NUL."""
    if not ros1:
        if not content or content[-1] != 0:
            return False
        content = content[:-1]
    try:
        content.decode()
    except UnicodeDecodeError:
        return False
    return True


def size_fits(lengths: np.ndarray, ends: np.ndarray, ros1: bool) -> np.ndarray:
    """Per message: its length is what rosbags accepts after the walked end (exact in ROS1)."""
    fits: np.ndarray = lengths == ends
    if not ros1:
        fits = (lengths >= ends) & (lengths <= ends + CDR_SLACK)
    return fits


def cdr_le(u8: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Per message: little-endian CDR encapsulation (rosbags also takes big-endian: slow path)."""
    ok: np.ndarray = lengths >= 4
    safe = np.where(ok, starts, 0)
    ok &= (u8[safe] == 0) & (u8[safe + 1] == 1)
    return ok


def leaf_type(fielddefs: Any, typename: str, path: str) -> str | None:
    """The primitive type at a dotted `path` of `typename` ("pose.position.x"), or None where
    the definition has no such primitive (a log's own definition may lack a field)."""
    current = typename
    parts = path.split(".")
    for i, name in enumerate(parts):
        defs = fielddefs.get(current)
        desc = dict(defs[1]).get(name) if defs is not None else None
        if desc is None:
            return None
        last = i == len(parts) - 1
        if int(desc[0]) == 1 and last:
            typ = str(desc[1][0])
            return typ if typ in SIZES else None
        if int(desc[0]) != 2 or last:
            return None
        current = str(desc[1])
    return None


def sequence_of(fielddefs: Any, typename: str, name: str) -> str | None:
    """The message type of the sequence field `name` of `typename` ("objects"), or None."""
    defs = fielddefs.get(typename)
    desc = dict(defs[1]).get(name) if defs is not None else None
    if desc is None or int(desc[0]) != 4 or int(desc[1][0][0]) != 2:
        return None
    return str(desc[1][0][1])
