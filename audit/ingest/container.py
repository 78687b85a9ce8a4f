"""The types every log reader shares: a `Container` (an open log handing out raw messages
topic by topic), its `Channel`s, the `TopicError` that costs one topic, and the magic bytes
that open each file format."""

from __future__ import annotations

import os
import stat
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from audit.errors import IngestError
from audit.ingest import budget
from audit.ingest.typestore import make_typestore

ROS1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"  # "0": the major version
MCAP_MAGIC_PREFIX = MCAP_MAGIC[:5]  # any major version
SQLITE_MAGIC = b"SQLite format 3\x00"

Decode = Callable[[bytes], Any]


class TopicError(Exception):
    """One topic cannot be read or decoded; costs that topic only (never leaves ingest)."""


@dataclass(frozen=True)
class Channel:
    """One topic of a log (all its connections together)."""

    topic: str
    msgtype: str  # the first connection's type; `msgtypes` lists all
    msgtypes: tuple[str, ...]
    msgcount: int


class Container(ABC):
    """An open log. Subclasses wrap one rosbags reader."""

    def __init__(self, path: Path, ros1: bool) -> None:
        self.path = path
        self.ros1 = ros1
        self.notes: list[str] = []  # warnings gathered while reading (fallbacks taken)
        self._stores: dict[int, Typestore] = {}
        self._by_definition: dict[tuple[object, str, str], Typestore] = {}
        self._default: Typestore | None = None

    @abstractmethod
    def connections(self) -> list[Connection]: ...

    @abstractmethod
    def raw(self, conns: list[Connection]) -> Iterator[tuple[Connection, int, bytes]]: ...

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release the files; the base holds none."""

    def channels(self) -> dict[str, Channel]:
        by_topic: dict[str, list[Connection]] = {}
        for c in self.connections():
            by_topic.setdefault(c.topic, []).append(c)
        out: dict[str, Channel] = {}
        for topic in sorted(by_topic):
            conns = by_topic[topic]
            types = tuple(dict.fromkeys(c.msgtype for c in conns))
            out[topic] = Channel(topic, types[0], types, sum(c.msgcount for c in conns))
        return out

    def _topic_conns(self, topic: str) -> list[Connection]:
        return [c for c in self.connections() if c.topic == topic]

    def messages(self, topic: str) -> Iterator[tuple[int, str, Decode, bytes]]:
        """(receive_ns, msgtype, decode, rawdata) of every message on `topic`, in time order,
        within the budgets of `audit.ingest.budget`: a type that demands too much, or a message
        shorter than its type's fewest bytes, costs the topic; a message over the message limit
        is skipped and the topic cut at the topic limit, each with a note."""
        conns = self._topic_conns(topic)
        decoders: dict[int, tuple[str, Decode, int]] = {}
        priced: dict[int, int] = {}  # store -> its elements unrolled, over the topic
        total = skipped = 0
        try:
            for conn, ns, raw in self.raw(conns):
                key = id(conn)
                if key not in decoders:
                    decoders[key] = (conn.msgtype, *self._priced_decoder(conn, priced))
                msgtype, decode, min_bytes = decoders[key]
                size = len(raw)
                if size < min_bytes:
                    raise TopicError(
                        f"type {msgtype} declares at least {min_bytes} bytes a message, "
                        f"a message has {size}; the definition does not fit the data"
                    )
                if size > budget.MAX_MESSAGE_BYTES:
                    skipped += 1
                    continue
                total += size
                if total > budget.MAX_TOPIC_BYTES:
                    self.notes.append(
                        f"{self.path}: topic '{topic}': cut after "
                        f"{budget.MAX_TOPIC_BYTES >> 20} MiB (the topic limit)"
                    )
                    break
                yield ns, msgtype, decode, raw
        except TopicError:
            raise
        except Exception as err:  # any reader failure mid-topic costs this topic only
            raise TopicError(f"cannot read messages: {brief(err)}") from err
        finally:
            if skipped:
                self.notes.append(
                    f"{self.path}: topic '{topic}': {skipped} messages over "
                    f"{budget.MAX_MESSAGE_BYTES >> 20} MiB (the message limit) skipped"
                )

    def _priced_decoder(self, conn: Connection, priced: dict[int, int]) -> tuple[Decode, int]:
        """The connection's decoder and its type's fewest bytes a message, or TopicError where
        its definition demands more than a message may (priced before rosbags generates its
        decoder, which unrolls fixed arrays into code), or where the topic's connections
        together would have rosbags unroll more than one type may."""
        store = self.typestore(conn)
        shape, why = budget.refusal(store.fielddefs, conn.msgtype)
        if why:
            raise TopicError(why)
        priced[id(store)] = shape.unrolled
        if sum(priced.values()) > budget.MAX_UNROLLED_ELEMENTS:
            raise TopicError(
                f"{len(priced)} definitions of the topic declare {sum(priced.values())} "
                f"fixed-array elements of strings or messages together "
                f"(limit {budget.MAX_UNROLLED_ELEMENTS}); not decoded"
            )
        return self.decoder(conn), shape.min_bytes

    def typestore(self, conn: Connection) -> Typestore:
        """The connection's own types (its embedded definition) or the project default."""
        key = id(conn)
        if key not in self._stores:
            # connections with one definition share its store (and rosbags' generated code)
            same = (conn.msgdef.format, conn.msgdef.data, conn.msgtype)
            if same not in self._by_definition:
                self._by_definition[same] = self._build_store(conn)
            self._stores[key] = self._by_definition[same]
        return self._stores[key]

    def _build_store(self, conn: Connection) -> Typestore:
        fmt = conn.msgdef.format
        if fmt == MessageDefinitionFormat.NONE:
            if self._default is None:
                self._default = make_typestore(self.ros1)
            if conn.msgtype not in self._default.fielddefs:
                raise TopicError(f"type {conn.msgtype} has no definition in the log")
            return self._default
        try:
            if fmt == MessageDefinitionFormat.MSG:
                types = get_types_from_msg(conn.msgdef.data, conn.msgtype)
            else:
                types = _idl_types(conn.msgdef.data)
            store = get_typestore(Stores.EMPTY)
            store.register(types)
        except Exception as err:
            raise TopicError(
                f"cannot parse the definition of {conn.msgtype}: {brief(err)}"
            ) from err
        if conn.msgtype not in store.fielddefs:
            raise TopicError(f"the log's definition does not define {conn.msgtype}")
        return store

    def decoder(self, conn: Connection) -> Decode:
        store = self.typestore(conn)
        msgtype = conn.msgtype
        if self.ros1:
            return lambda raw: store.deserialize_ros1(raw, msgtype)
        return lambda raw: store.deserialize_cdr(raw, msgtype)


_KINDS = (
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISDIR, "a folder"),
)


def require_regular(path: Path) -> None:
    """Raise IngestError unless `path` (links followed) is a regular file.

    Opening a FIFO blocks until a writer comes, reading a device never ends (and inside
    SQLite's open neither SIGTERM nor Ctrl-C gets through), so only regular files are ever
    opened as data; `os.stat` itself never blocks."""
    try:
        mode = os.stat(path).st_mode
    except OSError as err:
        raise IngestError(f"{path}: cannot open it: {err.strerror}") from err
    if stat.S_ISREG(mode):
        return
    kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    raise IngestError(f"{path}: {kind}, not a regular file; only regular files are read as logs")


def _idl_types(data: str) -> dict[str, Any]:
    sep = "=" * 80 + "\n"
    if not data.startswith(f"{sep}IDL: "):
        return dict(get_types_from_idl(data))
    types: dict[str, Any] = {}
    for part in data.split(sep)[1:]:
        _, idl = part.split("\n", 1)
        types.update(get_types_from_idl(idl))
    return types


def brief(err: BaseException) -> str:
    """One line describing `err` (type and first line of its message)."""
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0]}" if text else type(err).__name__
