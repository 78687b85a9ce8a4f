"""Batch decoding of the hot topics: raw messages gathered, a few thousand decoded at once.

rosbags deserializes one message at a time into Python objects (tens of microseconds an
odometry or claim message, milliseconds an ObjectArray of 100 objects). Here a topic's raw
messages are gathered into batches; each batch is joined into one byte buffer and read with
numpy through `Template`s (the field offsets of one layout, found by walking one message):
every message a template accepts is read with one gather per field, and only a message that
no template accepts (another layout, big-endian CDR, damage) is decoded by rosbags, alone,
and counted as a slow-path message. A decoder is used only where the topic's definition has
every field its role reads, so a message that fits no template still fits the role.

`BatchAcc` is the shared machinery (buffering, the slow path, failures, message order); a
subclass says how to find and read its messages (`FixedAcc` here for messages of one fixed
layout: odometry, light claims; `audit.ingest.fastobjects` for ObjectArrays).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from audit.ingest import decode as dec
from audit.ingest.container import Decode, brief
from audit.ingest.template import Misfit, Template, Walker, cdr_le, leaf_type, size_fits

BATCH_MESSAGES = 2048  # raw messages held before a batch is decoded (a few MB)
MAX_WALKS = 8  # templates walked per batch: beyond it misfits are rosbags' (hostile data)
MAX_TEMPLATES = 16  # templates kept per topic


@dataclass
class Group:
    """Decoded messages of one batch: their indices in the batch (ascending), header stamps
    (0 where none), per message its row count, and the rows' int and float fields."""

    index: np.ndarray
    stamps: np.ndarray
    counts: np.ndarray
    ints: np.ndarray  # (rows, n_ints) int64
    floats: np.ndarray  # (rows, n_floats) float64


class BatchAcc:
    """Collects one topic's raw messages and decodes them in batches.

    `push` takes every message; `flush` (called by `push` when a batch is full, and by the
    reader at the end of the topic) decodes what is pending. A message rosbags cannot decode
    is counted in `failed` (the first one's error in `first_failure`) and costs itself only.
    """

    n_ints = 0
    n_floats = 0

    def __init__(self, store: Any, ros1: bool) -> None:
        self.store = store
        self.ros1 = ros1
        self.templates: list[Any] = []
        self.fast = 0  # messages decoded in batches
        self.slow = 0  # messages decoded one by one by rosbags
        self.failed = 0
        self.first_failure = ""
        self._raws: list[bytes] = []
        self._recv: list[int] = []
        self._decodes: list[Decode] = []
        self._stamps: list[np.ndarray] = []
        self._counts: list[np.ndarray] = []
        self._ints: list[np.ndarray] = []
        self._floats: list[np.ndarray] = []
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def push(self, raw: bytes, receive_ns: int, decode: Decode) -> None:
        self._raws.append(raw)
        self._recv.append(receive_ns)
        self._decodes.append(decode)
        if len(self._raws) >= BATCH_MESSAGES:
            self.flush()

    def flush(self) -> None:
        raws, recv, decodes = self._raws, self._recv, self._decodes
        self._raws, self._recv, self._decodes = [], [], []
        n = len(raws)
        if not n:
            return
        lengths = np.fromiter(map(len, raws), dtype=np.int64, count=n)
        starts = np.zeros(n, dtype=np.int64)
        np.cumsum(lengths[:-1], out=starts[1:])
        u8 = np.frombuffer(b"".join(raws), dtype=np.uint8)
        try:
            groups = self.batch(u8, starts, lengths, raws)
        except (Misfit, IndexError, ValueError):  # bytes no check foresaw: all to rosbags
            groups = []
        done = np.zeros(n, dtype=bool)
        for g in groups:
            done[g.index] = True
        self.fast += int(done.sum())
        slow = self._slow(np.flatnonzero(~done), raws, decodes, recv)
        if slow is not None:
            groups.append(slow)
        self._keep(groups, np.asarray(recv, dtype=np.int64))

    # -- for subclasses --------------------------------------------------------------------

    def batch(
        self, u8: np.ndarray, starts: np.ndarray, lengths: np.ndarray, raws: list[bytes]
    ) -> list[Group]:
        """The messages some template accepts, decoded: the topic's templates first, then
        templates walked from the first message still left (at most MAX_WALKS a batch)."""
        todo = self.candidates(u8, starts, lengths)
        groups: list[Group] = []
        for tpl in self.templates:
            if not len(todo):
                break
            todo = self._take(tpl, u8, starts, lengths, todo, groups)
        walks = 0
        while len(todo) and walks < MAX_WALKS and len(self.templates) < MAX_TEMPLATES:
            walks += 1
            first = int(todo[0])
            tpl = self.walk(raws[first])
            if tpl is None or not self.accepts(tpl, u8, starts[todo[:1]], lengths[todo[:1]])[0]:
                todo = todo[1:]  # no template of its own: rosbags decodes it
                continue
            self.templates.append(tpl)
            todo = self._take(tpl, u8, starts, lengths, todo, groups)
        return groups

    def _take(
        self,
        tpl: Any,
        u8: np.ndarray,
        starts: np.ndarray,
        lengths: np.ndarray,
        todo: np.ndarray,
        groups: list[Group],
    ) -> np.ndarray:
        ok = self.accepts(tpl, u8, starts[todo], lengths[todo])
        if ok.any():
            groups.append(self.read(tpl, u8, starts, todo[ok]))
        left: np.ndarray = todo[~ok]
        return left

    def candidates(self, u8: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        """The messages worth trying a template on (little-endian CDR, or any ROS1)."""
        if self.ros1:
            return np.arange(len(starts), dtype=np.int64)
        return np.flatnonzero(cdr_le(u8, starts, lengths))

    def walk(self, raw: bytes) -> Any:
        """A template walked from this message, or None (it has none)."""
        raise NotImplementedError

    def accepts(
        self, tpl: Any, u8: np.ndarray, starts: np.ndarray, lengths: np.ndarray
    ) -> np.ndarray:
        """Per message (its start and length in `u8`): the template fits it exactly."""
        raise NotImplementedError

    def read(self, tpl: Any, u8: np.ndarray, starts: np.ndarray, index: np.ndarray) -> Group:
        """The messages `index` (of `starts`), which the template accepts, decoded."""
        raise NotImplementedError

    def from_msg(self, msg: Any) -> tuple[int, list[tuple[int, ...]], list[tuple[float, ...]]]:
        """A rosbags message: (header stamp ns or 0, rows' ints, rows' floats)."""
        raise NotImplementedError

    # -- the slow path and the order of messages ---------------------------------------------

    def _slow(
        self, index: np.ndarray, raws: list[bytes], decodes: list[Decode], recv: list[int]
    ) -> Group | None:
        kept: list[int] = []
        stamps: list[int] = []
        counts: list[int] = []
        ints: list[tuple[int, ...]] = []
        floats: list[tuple[float, ...]] = []
        for i in index.tolist():
            self.slow += 1
            try:
                msg = decodes[i](raws[i])
            except Exception as err:  # a message that does not decode costs that message only
                self.failed += 1
                self.first_failure = self.first_failure or brief(err)
                continue
            stamp, rows_i, rows_f = self.from_msg(msg)
            kept.append(i)
            stamps.append(stamp)
            counts.append(len(rows_i))
            ints.extend(rows_i)
            floats.extend(rows_f)
        if not kept:
            return None
        return Group(
            np.asarray(kept, dtype=np.int64),
            np.asarray(stamps, dtype=np.int64),
            np.asarray(counts, dtype=np.int64),
            np.asarray(ints, dtype=np.int64).reshape(len(ints), self.n_ints),
            np.asarray(floats, dtype=np.float64).reshape(len(floats), self.n_floats),
        )

    def _keep(self, groups: list[Group], recv: np.ndarray) -> None:
        """The batch's decoded messages, put back in the order they were read."""
        if not groups:
            return
        index = np.concatenate([g.index for g in groups])
        counts = np.concatenate([g.counts for g in groups])
        stamps = np.concatenate([g.stamps for g in groups])
        order = np.argsort(index, kind="stable")
        first_row = np.zeros(len(counts), dtype=np.int64)
        np.cumsum(counts[:-1], out=first_row[1:])
        rows = _ranges(first_row[order], counts[order])
        self._stamps.append(np.where(stamps[order] > 0, stamps[order], recv[index[order]]))
        self._counts.append(counts[order])
        self._ints.append(np.concatenate([g.ints for g in groups])[rows])
        self._floats.append(np.concatenate([g.floats for g in groups])[rows])
        self._n += len(index)

    def gathered(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(stamps ns, row counts, ints, floats) of every message kept, in read order."""
        self.flush()
        if not self._stamps:
            z = np.zeros(0, dtype=np.int64)
            return (
                z,
                z,
                np.zeros((0, self.n_ints), np.int64),
                np.zeros((0, self.n_floats), np.float64),
            )
        return (
            np.concatenate(self._stamps),
            np.concatenate(self._counts),
            np.concatenate(self._ints),
            np.concatenate(self._floats),
        )


def _ranges(first: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The row indices first[k] .. first[k] + counts[k] - 1 for every k, in order."""
    total = int(counts.sum())
    ends = np.cumsum(counts)
    rows: np.ndarray = np.repeat(first - (ends - counts), counts)
    rows += np.arange(total, dtype=np.int64)
    return rows


def header_stamps(tpl: Template, u8: np.ndarray, starts: np.ndarray, prefix: str) -> np.ndarray:
    """sec * 1e9 + nanosec of the header at `prefix` ("header." or "") of each start."""
    sec = tpl.read(u8, starts, f"{prefix}stamp.sec").astype(np.int64)
    nsec = tpl.read(u8, starts, f"{prefix}stamp.nanosec").astype(np.int64)
    stamps: np.ndarray = sec * 1_000_000_000 + nsec
    return stamps


# --- messages of one fixed layout -----------------------------------------------------------


@dataclass(frozen=True)
class FixedKind:
    """A message type whose every field the role reads lies outside any sequence."""

    typename: str
    ints: tuple[str, ...]
    floats: tuple[str, ...]
    from_msg: Callable[[Any], tuple[tuple[int, ...], tuple[float, ...]]]
    columns: Callable[[np.ndarray, np.ndarray, np.ndarray], dict[str, np.ndarray]]

    def fits(self, fielddefs: Any) -> bool:
        """The definition has every field read, and a header stamp."""
        paths = (*self.ints, *self.floats, "header.stamp.sec", "header.stamp.nanosec")
        return all(leaf_type(fielddefs, self.typename, p) is not None for p in paths)


def _odometry_fields(msg: Any) -> tuple[tuple[int, ...], tuple[float, ...]]:
    p = msg.pose.pose.position
    q = msg.pose.pose.orientation
    v = msg.twist.twist.linear
    return (), (p.x, p.y, q.x, q.y, q.z, q.w, v.x, v.y, v.z)


def _claim_fields(msg: Any) -> tuple[tuple[int, ...], tuple[float, ...]]:
    return (int(bool(msg.has_light)), int(msg.light_id), int(msg.state)), (float(msg.confidence),)


ODOMETRY = FixedKind(
    "nav_msgs/msg/Odometry",
    (),
    tuple(
        f"{part}.{axis}"
        for part, axes in (
            ("pose.pose.position", "xy"),
            ("pose.pose.orientation", "xyzw"),
            ("twist.twist.linear", "xyz"),
        )
        for axis in axes
    ),
    _odometry_fields,
    lambda stamps, ints, floats: dec.odometry_columns(stamps, floats),
)
LIGHT_CLAIM = FixedKind(
    "audit_msgs/msg/TrafficLightClaim",
    ("has_light", "light_id", "state"),
    ("confidence",),
    _claim_fields,
    lambda stamps, ints, floats: dec.light_claim_columns(
        stamps, ints[:, 0], ints[:, 1], ints[:, 2], floats[:, 0]
    ),
)
FIXED_KINDS = {kind.typename: kind for kind in (ODOMETRY, LIGHT_CLAIM)}


class FixedAcc(BatchAcc):
    """Messages of one fixed layout per template (odometry, light claims)."""

    def __init__(self, store: Any, ros1: bool, kind: FixedKind) -> None:
        super().__init__(store, ros1)
        self.kind = kind
        self.n_ints = len(kind.ints)
        self.n_floats = len(kind.floats)
        self.origin = 0 if ros1 else 4  # where the message's fields begin

    def columns(self) -> dict[str, np.ndarray]:
        stamps, _counts, ints, floats = self.gathered()
        return self.kind.columns(stamps, ints, floats)

    def from_msg(self, msg: Any) -> tuple[int, list[tuple[int, ...]], list[tuple[float, ...]]]:
        ints, floats = self.kind.from_msg(msg)
        return dec.stamp_ns(msg, 0), [ints], [floats]

    def walk(self, raw: bytes) -> Template | None:
        try:
            return Walker(self.store.fielddefs, raw, self.ros1).walk(
                self.kind.typename, self.origin
            )
        except Misfit:
            return None

    def accepts(
        self, tpl: Template, u8: np.ndarray, starts: np.ndarray, lengths: np.ndarray
    ) -> np.ndarray:
        ok = size_fits(lengths, np.full(len(lengths), self.origin + tpl.size), self.ros1)
        if ok.any():
            sel = np.flatnonzero(ok)
            ok[sel] = tpl.matches(u8, starts[sel] + self.origin)
        return ok

    def read(
        self,
        tpl: Template,
        u8: np.ndarray,
        starts: np.ndarray,
        index: np.ndarray,
    ) -> Group:
        at = starts[index] + self.origin
        ints = [tpl.read(u8, at, p).astype(np.int64) for p in self.kind.ints]
        floats = [tpl.read(u8, at, p).astype(np.float64) for p in self.kind.floats]
        n = len(index)
        return Group(
            index,
            header_stamps(tpl, u8, at, "header."),
            np.ones(n, dtype=np.int64),
            np.stack(ints, axis=1) if ints else np.zeros((n, 0), np.int64),
            np.stack(floats, axis=1) if floats else np.zeros((n, 0), np.float64),
        )
