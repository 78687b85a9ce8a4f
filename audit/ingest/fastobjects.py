"""derived_object_msgs/ObjectArray decoded in batches straight from the serialized bytes.

Deserializing an ObjectArray of ~100 objects with rosbags builds thousands of Python objects
and costs milliseconds. Objects in one array almost always share one layout (same frame_id,
same number of polygon points and dimensions), and arrays of one topic share it too, so a
batch of arrays is a table: the header and count of each array at fixed offsets, then
`count` objects of one stride. A template (`ArrayTemplate`) is walked once per layout with
the log's own field definitions (ROS1 Noetic and ROS2 Humble differ in SolidPrimitive); every
array of a batch is checked against it at once (header lengths and strings, the count against
the message size, every object's lengths and strings) and every field of every object read
with one gather. An array that fits no template (mixed layouts, big-endian CDR, odd CDR
strides, damage) is decoded by rosbags instead, so the result never depends on the shortcut.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from audit.ingest import decode as dec
from audit.ingest.batch import BatchAcc, Group, header_stamps
from audit.ingest.template import (
    Misfit,
    Template,
    Walker,
    gather,
    leaf_type,
    sequence_of,
    size_fits,
)

OBJECT = "derived_object_msgs/msg/Object"
ARRAY = "derived_object_msgs/msg/ObjectArray"
INTS = ("id", "classification")
FLOATS = (
    "pose.position.x",
    "pose.position.y",
    "pose.orientation.x",
    "pose.orientation.y",
    "pose.orientation.z",
    "pose.orientation.w",
    "twist.linear.x",
    "twist.linear.y",
    "twist.linear.z",
)
DIMS = ("shape.dimensions[0]", "shape.dimensions[1]")  # a box's length and width


def fits(fielddefs: Any) -> bool:
    """The definition is an ObjectArray of header and objects whose objects have every field
    the role reads (else rosbags decodes, and the role says what is missing)."""
    defs = fielddefs.get(ARRAY)
    if defs is None or [f[0] for f in defs[1]] != ["header", "objects"]:
        return False
    if sequence_of(fielddefs, ARRAY, "objects") != OBJECT:
        return False
    paths = (*INTS, *FLOATS, "shape.type")
    header = ("header.stamp.sec", "header.stamp.nanosec")
    shape = dict(fielddefs[OBJECT][1]).get("shape") if OBJECT in fielddefs else None
    if shape is None or int(shape[0]) != 2 or shape[1] not in fielddefs:
        return False
    return (
        "dimensions" in dict(fielddefs[shape[1]][1])
        and all(leaf_type(fielddefs, OBJECT, p) is not None for p in paths)
        and all(leaf_type(fielddefs, ARRAY, p) is not None for p in header)
    )


def fast_layout(container: Any, topic: str) -> Any:
    """The one typestore of every connection of `topic`, or None (several: rosbags decodes)."""
    conns = [c for c in container.connections() if c.topic == topic]
    stores = {id(container.typestore(c)): container.typestore(c) for c in conns}
    if len(stores) != 1:
        return None
    return next(iter(stores.values()))


@dataclass
class ArrayTemplate:
    """One layout of ObjectArray: the header (offsets from the message start), where the
    object count lies, and one object's layout (offsets from the object's start; None when
    walked from an empty array, which then accepts only empty arrays)."""

    header: Template
    count_off: int
    obj: Template | None

    @property
    def first_obj(self) -> int:
        return self.count_off + 4


class ObjectsAcc(BatchAcc):
    """ObjectArray rows: per message its stamp and object count, per object its fields."""

    n_ints = len(INTS)
    n_floats = len(FLOATS) + len(DIMS)

    def __init__(self, store: Any, ros1: bool) -> None:
        super().__init__(store, ros1)
        self.origin = 0 if ros1 else 4

    def arrays(self) -> dec.ObjectArrays:
        stamps, counts, ints, floats = self.gathered()
        if not len(stamps):
            return dec.ObjectArrays.empty()
        return dec.object_arrays(stamps, counts, ints, floats)

    def from_msg(self, msg: Any) -> tuple[int, list[tuple[int, ...]], list[tuple[float, ...]]]:
        one = dec.ObjectAcc()
        one.add(msg, 0)
        ints: list[tuple[int, ...]] = list(one.ints)
        return one.stamps[0], ints, one.vals

    def walk(self, raw: bytes) -> ArrayTemplate | None:
        walker = Walker(self.store.fielddefs, raw, self.ros1)
        header = Template()
        try:
            desc = self.store.fielddefs[ARRAY][1][0][1]
            pos = walker.node(desc, self.origin, "header", header, 0)
            count_off = walker.align(pos, 4)
            count = walker.u32(count_off)
            obj = walker.walk(OBJECT, count_off + 4) if count else None
        except Misfit:
            return None
        return ArrayTemplate(header, count_off, obj)

    def accepts(
        self, tpl: ArrayTemplate, u8: np.ndarray, starts: np.ndarray, lengths: np.ndarray
    ) -> np.ndarray:
        ok, counts = self._arrays_fit(tpl, u8, starts, lengths)
        if tpl.obj is None or not ok.any():
            return ok
        sel = np.flatnonzero(ok & (counts > 0))
        rows, owner = _object_starts(starts[sel] + tpl.first_obj, counts[sel], tpl.obj.size)
        bad = ~tpl.obj.matches(u8, rows)
        if bad.any():
            ok[sel[np.unique(owner[bad])]] = False
        return ok

    def _arrays_fit(
        self, tpl: ArrayTemplate, u8: np.ndarray, starts: np.ndarray, lengths: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Per message: header and count fit the template, and the size the count implies is
        the message's; and the counts."""
        ok = lengths >= tpl.first_obj
        sel = np.flatnonzero(ok)
        ok[sel] = tpl.header.matches(u8, starts[sel])
        sel = np.flatnonzero(ok)
        counts = np.zeros(len(starts), dtype=np.int64)
        counts[sel] = gather(u8, starts[sel] + tpl.count_off, "<u4")
        if tpl.obj is None:
            ends = np.full(len(starts), tpl.first_obj, dtype=np.int64)
            ok &= counts == 0
        else:
            ends = tpl.first_obj + counts * tpl.obj.size
            if not self.ros1 and tpl.obj.size % 8:
                # the next object would start at another alignment phase: layouts differ
                ok &= counts <= 1
        ok &= size_fits(lengths, ends, self.ros1)
        return ok, counts

    def read(
        self, tpl: ArrayTemplate, u8: np.ndarray, starts: np.ndarray, index: np.ndarray
    ) -> Group:
        at = starts[index]
        counts = gather(u8, at + tpl.count_off, "<u4").astype(np.int64)
        stamps = header_stamps(tpl.header, u8, at, "header.")
        if tpl.obj is None or not counts.any():
            empty_i = np.zeros((0, self.n_ints), np.int64)
            return Group(index, stamps, counts, empty_i, np.zeros((0, self.n_floats)))
        obj = tpl.obj
        rows, _owner = _object_starts(at + tpl.first_obj, counts, obj.size)
        ints = np.stack([obj.read(u8, rows, p).astype(np.int64) for p in INTS], axis=1)
        floats = [obj.read(u8, rows, p).astype(np.float64) for p in FLOATS]
        if all(d in obj.leaves for d in DIMS):
            box = obj.read(u8, rows, "shape.type").astype(np.int64) == dec.BOX
            for d in DIMS:
                floats.append(np.where(box, obj.read(u8, rows, d).astype(np.float64), np.nan))
        else:
            floats += [np.full(len(rows), np.nan), np.full(len(rows), np.nan)]
        return Group(index, stamps, counts, ints, np.stack(floats, axis=1))


def _object_starts(
    first: np.ndarray, counts: np.ndarray, size: int
) -> tuple[np.ndarray, np.ndarray]:
    """Byte start of every object (`counts` objects of `size` bytes from each `first`) and
    the position in `first` of the message it belongs to."""
    owner = np.repeat(np.arange(len(first), dtype=np.int64), counts)
    ends = np.cumsum(counts)
    within = np.arange(int(counts.sum()), dtype=np.int64) - np.repeat(ends - counts, counts)
    return first[owner] + within * size, owner
