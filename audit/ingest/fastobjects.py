"""Fast decoding of derived_object_msgs/ObjectArray straight from the serialized bytes.

Deserializing an ObjectArray of ~100 objects with rosbags builds thousands of Python objects
and costs about 5 ms (measured: 7 of 8 s of a 30 s busy log). Objects in one array almost
always share one layout (same frame_id, same number of polygon points and dimensions), so
the array is a strided table: walk the first object with the log's own field definitions
(ROS1 Noetic and ROS2 Humble differ in SolidPrimitive), check that every object has the same
lengths at the same offsets, then read each wanted field for all objects as one strided
numpy view. Any message that does not fit (mixed layouts, big-endian CDR, odd alignment) is
decoded by rosbags instead, so the result never depends on the shortcut.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from audit.ingest.decode import BOX, ObjectAcc, ObjectArrays, yaw_from_quaternion

OBJECT = "derived_object_msgs/msg/Object"
ARRAY = "derived_object_msgs/msg/ObjectArray"
_SIZES = {
    "bool": 1, "int8": 1, "uint8": 1, "byte": 1, "char": 1,
    "int16": 2, "uint16": 2,
    "int32": 4, "uint32": 4, "float32": 4,
    "int64": 8, "uint64": 8, "float64": 8,
}  # fmt: skip
_DTYPES = {
    "bool": "u1", "int8": "i1", "uint8": "u1", "byte": "u1", "char": "u1",
    "int16": "<i2", "uint16": "<u2",
    "int32": "<i4", "uint32": "<u4", "float32": "<f4",
    "int64": "<i8", "uint64": "<u8", "float64": "<f8",
}  # fmt: skip
WANTED = (
    "id",
    "classification",
    "pose.position.x",
    "pose.position.y",
    "pose.orientation.x",
    "pose.orientation.y",
    "pose.orientation.z",
    "pose.orientation.w",
    "twist.linear.x",
    "twist.linear.y",
    "twist.linear.z",
    "shape.type",
)


class _Misfit(Exception):
    """This message does not fit the strided shortcut."""


@dataclass
class _Walk:
    """Offsets found by walking one serialized value."""

    leaves: dict[str, tuple[int, str]] = field(default_factory=dict)  # path -> (offset, dtype)
    lengths: dict[str, tuple[int, int]] = field(default_factory=dict)  # path -> (offset, value)


class _Walker:
    def __init__(self, store: Any, buf: bytes, ros1: bool) -> None:
        self.defs = store.fielddefs
        self.buf = buf
        self.ros1 = ros1

    def align(self, pos: int, n: int) -> int:
        if self.ros1 or n <= 1:
            return pos
        rel = pos - 4  # CDR aligns relative to the end of the 4-byte encapsulation header
        return 4 + (rel + n - 1) // n * n

    def u32(self, pos: int) -> int:
        if pos + 4 > len(self.buf):
            raise _Misfit
        return int.from_bytes(self.buf[pos : pos + 4], "little")

    def message(self, typename: str, pos: int, prefix: str, out: _Walk) -> int:
        for name, desc in self.defs[typename][1]:
            pos = self.node(desc, pos, f"{prefix}{name}", out)
        return pos

    def node(self, desc: Any, pos: int, path: str, out: _Walk) -> int:
        kind = int(desc[0])
        if kind == 1:  # BASE
            return self.base(desc[1][0], pos, path, out)
        if kind == 2:  # NAME
            return self.message(desc[1], pos, f"{path}.", out)
        sub, count = desc[1]
        if kind == 4:  # SEQUENCE: a u32 length first
            pos = self.align(pos, 4)
            count = self.u32(pos)
            out.lengths[path] = (pos, count)
            pos += 4
        if count > 64:  # long sequences inside an object are not worth walking
            raise _Misfit
        for i in range(count):
            pos = self.node(sub, pos, f"{path}[{i}]", out)
        return pos

    def base(self, typ: str, pos: int, path: str, out: _Walk) -> int:
        if typ == "string":
            pos = self.align(pos, 4)
            n = self.u32(pos)
            out.lengths[path] = (pos, n)
            return pos + 4 + n
        size = _SIZES.get(typ)
        if size is None:
            raise _Misfit
        pos = self.align(pos, size)
        out.leaves[path] = (pos, _DTYPES[typ])
        return pos + size


def fast_layout(container: Any, topic: str) -> Any:
    """The typestore to walk ObjectArrays of `topic` with, or None (use rosbags)."""
    conns = [c for c in container.connections() if c.topic == topic]
    stores = {id(container.typestore(c)): container.typestore(c) for c in conns}
    if len(stores) != 1:
        return None
    store = next(iter(stores.values()))
    if ARRAY not in store.fielddefs or OBJECT not in store.fielddefs:
        return None
    return store


class FastObjectAcc:
    """Collects ObjectArray rows; `add_raw` tries the shortcut, `add` takes decoded messages."""

    def __init__(self, store: Any) -> None:
        self.store = store
        self.stamps: list[int] = []
        self.counts: list[int] = []
        self.chunks: list[dict[str, np.ndarray]] = []
        self.fast = 0  # messages decoded by the shortcut (for the benchmark)

    def __len__(self) -> int:
        return len(self.stamps)

    def add_raw(self, raw: bytes, receive_ns: int, ros1: bool) -> bool:
        try:
            stamp, count, cols = _strided(self.store, raw, ros1)
        except (_Misfit, KeyError, IndexError, ValueError):
            return False
        self.stamps.append(stamp if stamp > 0 else receive_ns)
        self.counts.append(count)
        self.chunks.append(cols)
        self.fast += 1
        return True

    def add(self, msg: Any, receive_ns: int) -> None:
        one = ObjectAcc()
        one.add(msg, receive_ns)
        arrays = one.arrays()
        self.stamps.append(int(arrays.stamps_ns[0]))
        self.counts.append(int(arrays.counts[0]))
        self.chunks.append(arrays.rows)

    def arrays(self) -> ObjectArrays:
        if not self.chunks:
            return ObjectArrays.empty()
        counts = np.asarray(self.counts, dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        keys = self.chunks[0].keys()
        rows = {k: np.concatenate([c[k] for c in self.chunks]) for k in keys}
        rows["track_id"] = rows["track_id"].astype(np.int64)
        rows["classification"] = rows["classification"].astype(np.int64)
        return ObjectArrays(np.asarray(self.stamps, dtype=np.int64), starts, counts, rows)


def _strided(store: Any, raw: bytes, ros1: bool) -> tuple[int, int, dict[str, np.ndarray]]:
    """(header stamp ns, object count, row columns) of one serialized ObjectArray."""
    if not ros1 and raw[:2] != b"\x00\x01":  # only little-endian CDR
        raise _Misfit
    walker = _Walker(store, raw, ros1)
    head = _Walk()
    pos = 0 if ros1 else 4
    array_fields = store.fielddefs[ARRAY][1]
    if [f[0] for f in array_fields] != ["header", "objects"]:
        raise _Misfit
    pos = walker.node(array_fields[0][1], pos, "header", head)
    pos = walker.align(pos, 4)
    count = walker.u32(pos)
    pos += 4
    stamp = _stamp(raw, head)
    if count == 0:
        return stamp, 0, ObjectArrays.empty().rows
    first = _Walk()
    start = pos
    end = walker.message(OBJECT, start, "", first)
    size = end - start
    if not ros1 and size % 8:
        # the next object would start at another alignment phase: layouts differ
        raise _Misfit
    if start + size * count > len(raw) or len(raw) - (start + size * count) > 7:
        raise _Misfit
    _check_uniform(raw, first, count, size)
    return stamp, count, _columns(raw, first, count, size)


def _stamp(raw: bytes, head: _Walk) -> int:
    sec_off, _ = head.leaves["header.stamp.sec"]
    nsec_off, _ = head.leaves["header.stamp.nanosec"]
    sec = int.from_bytes(raw[sec_off : sec_off + 4], "little", signed=True)
    nsec = int.from_bytes(raw[nsec_off : nsec_off + 4], "little")
    return sec * 1_000_000_000 + nsec


def _view(raw: bytes, offset: int, dtype: str, count: int, size: int) -> np.ndarray:
    return np.ndarray((count,), dtype=np.dtype(dtype), buffer=raw, offset=offset, strides=(size,))


def _check_uniform(raw: bytes, first: _Walk, count: int, size: int) -> None:
    """Every object carries the first one's string and sequence lengths at the same offsets."""
    for offset, value in first.lengths.values():
        if np.any(_view(raw, offset, "<u4", count, size) != value):
            raise _Misfit


def _columns(raw: bytes, first: _Walk, count: int, size: int) -> dict[str, np.ndarray]:
    got = {key: _view(raw, *first.leaves[key], count, size).astype(np.float64) for key in WANTED}
    box = got["shape.type"] == BOX
    dims = [first.leaves.get(f"shape.dimensions[{i}]") for i in (0, 1)]
    nan = np.full(count, np.nan)
    if dims[0] is not None and dims[1] is not None:
        length = np.where(box, _view(raw, *dims[0], count, size), nan)
        width = np.where(box, _view(raw, *dims[1], count, size), nan)
    else:
        length, width = nan, nan.copy()
    with np.errstate(over="ignore", invalid="ignore"):  # damaged data: read.py drops it
        speed = np.sqrt(
            got["twist.linear.x"] ** 2 + got["twist.linear.y"] ** 2 + got["twist.linear.z"] ** 2
        )
    return {
        "track_id": got["id"].astype(np.int64),
        "classification": got["classification"].astype(np.int64),
        "x_m": got["pose.position.x"],
        "y_m": got["pose.position.y"],
        "yaw_rad": yaw_from_quaternion(
            got["pose.orientation.x"],
            got["pose.orientation.y"],
            got["pose.orientation.z"],
            got["pose.orientation.w"],
        ),
        "speed_mps": speed,
        "length_m": np.asarray(length, dtype=np.float64),
        "width_m": np.asarray(width, dtype=np.float64),
    }
