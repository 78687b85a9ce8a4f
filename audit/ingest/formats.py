"""Container formats: a registry of readers that hand out raw messages topic by topic.

Each format has a probe (does this path look like mine?) and opens a `Container`
(`audit.ingest.container`). A container
lists its topics (ROS1 connections grouped by topic) and, per topic, yields
``(receive_ns, decode, rawdata)`` where `decode` turns the raw bytes into a message object.

Why not `rosbags.highlevel.AnyReader` as a whole: it parses every connection's embedded
definition at open and fails for the whole bag when one cannot be parsed (ROS2 service-event
schemas). Here each connection gets its own typestore, built lazily from its own definition
(or the project's default store when the bag embeds none), so one undecodable topic costs
only that topic. This module, `read.py`, `fastobjects.py` and `recover/` (logs cut off
before their index or footer was written) are the only readers of log files.
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.interfaces import Connection
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag2 import Reader as Reader2

from audit.errors import IngestError
from audit.ingest.container import (
    MCAP_MAGIC_PREFIX,
    ROS1_MAGIC,
    SQLITE_MAGIC,
    Container,
    Decode,
    brief,
    require_regular,
)
from audit.ingest.recover import recover_db3, recover_mcap, recover_ros1, sqlite_pages_missing


class _ReaderContainer(Container):
    """A container around an open rosbags Reader (rosbag1 or rosbag2)."""

    def __init__(self, path: Path, reader: Any, ros1: bool) -> None:
        super().__init__(path, ros1)
        self._reader = reader
        self._conns: list[Connection] = list(reader.connections)

    def connections(self) -> list[Connection]:
        return self._conns

    def raw(self, conns: list[Connection]) -> Iterator[tuple[Connection, int, bytes]]:
        if not conns:
            return iter(())
        messages: Iterator[tuple[Connection, int, bytes]] = self._reader.messages(connections=conns)
        return iter(messages)

    def close(self) -> None:
        # closing a half-broken file must not hide the real error
        with contextlib.suppress(Exception):
            self._reader.close()


def _open_reader(path: Path, ros1: bool) -> Any:
    """An open rosbags reader; any failure becomes one IngestError line."""
    try:
        reader = Reader1(path) if ros1 else Reader2(path)
        reader.open()
    except Exception as err:
        raise IngestError(f"{path}: cannot open the log: {brief(err)}") from err
    return reader


class Rosbag2Folder(Container):
    """A rosbag2 folder; falls back to its bare data files when the folder reads badly.

    rosbags 0.11.9 yields no messages for a folder whose metadata.yaml disagrees with the
    data file on QoS, and refuses a whole folder for one unsupported serialization format;
    the bare storage files still read, so those topics are read from them instead.
    """

    def __init__(self, path: Path) -> None:
        super().__init__(path, ros1=False)
        self._files = sorted(p for p in path.iterdir() if p.suffix in (".mcap", ".db3"))
        for data in sorted({*self._files, *_named_files(path)}):
            require_regular(data)  # before rosbags opens any of them
        self._bare: list[Container] | None = None
        try:
            self._folder: _ReaderContainer | None = _ReaderContainer(
                path, _open_reader(path, ros1=False), ros1=False
            )
        except IngestError as err:
            if not self._files:
                raise
            self._folder = None
            self.notes.append(f"{path}: folder unreadable ({err}); read its data files instead")

    def _bare_containers(self) -> list[Container]:
        """The data files, each opened like a bare file (a cut-off one is recovered)."""
        if self._bare is None:
            self._bare = [open_container(f) for f in self._files]
            for bare in self._bare:
                self.notes.extend(bare.notes)
        return self._bare

    def connections(self) -> list[Connection]:
        if self._folder is not None:
            return self._folder.connections()
        return [c for b in self._bare_containers() for c in b.connections()]

    def raw(self, conns: list[Connection]) -> Iterator[tuple[Connection, int, bytes]]:
        raise NotImplementedError  # messages() is overridden

    def messages(self, topic: str) -> Iterator[tuple[int, str, Decode, bytes]]:
        expected = sum(c.msgcount for c in self._topic_conns(topic))
        got = 0
        if self._folder is not None:
            for item in self._folder.messages(topic):
                got += 1
                yield item
            if got or not expected or not self._files:
                return
            self.notes.append(
                f"{self.path}: topic {topic}: folder yielded 0 of {expected} messages "
                "(metadata.yaml disagrees with the data file); read the data file instead"
            )
        for bare in self._bare_containers():
            yield from bare.messages(topic)

    def close(self) -> None:
        for c in [self._folder, *(self._bare or [])]:
            if c is not None:
                c.close()


def _named_files(folder: Path) -> list[Path]:
    """The entries of `folder` (not folders) whose names metadata.yaml mentions: rosbags opens
    each file the metadata names by its bare name in the folder, with any suffix. A name
    merely mentioned is checked too: refusing a FIFO the metadata does not name costs less
    than parsing it here a second time."""
    try:
        text = (folder / "metadata.yaml").read_text(encoding="utf-8", errors="replace")
        entries = [p for p in folder.iterdir() if not p.is_dir()]
    except OSError:  # rosbags says why
        return []
    return [p for p in entries if p.name in text]


@dataclass(frozen=True)
class Format:
    name: str
    probe: Callable[[Path], bool]
    open: Callable[[Path], Container]


_FORMATS: dict[str, Format] = {}


def register_format(
    name: str, probe: Callable[[Path], bool]
) -> Callable[[Callable[[Path], Container]], Callable[[Path], Container]]:
    """Register an opener for paths that `probe` accepts; a name registered twice is an error."""

    def deco(opener: Callable[[Path], Container]) -> Callable[[Path], Container]:
        if name in _FORMATS:
            raise ValueError(f"input format {name!r} is already registered")
        _FORMATS[name] = Format(name, probe, opener)
        return opener

    return deco


def list_formats() -> list[str]:
    return list(_FORMATS)


def _head(path: Path, n: int = 16) -> bytes:
    try:
        with path.open("rb") as f:
            return f.read(n)
    except OSError:
        return b""


def _is_file(path: Path, suffix: str) -> bool:
    return path.is_file() and path.suffix.lower() == suffix


@register_format("ros1", lambda p: _is_file(p, ".bag"))
def _open_ros1(path: Path) -> Container:
    try:
        return _ReaderContainer(path, _open_reader(path, ros1=True), ros1=True)
    except IngestError as err:
        if not _head(path, len(ROS1_MAGIC) + 1).startswith(ROS1_MAGIC):
            raise
        return _recovered(err, lambda: recover_ros1(path, "its index is missing or damaged"))


@register_format("rosbag2", lambda p: p.is_dir() and (p / "metadata.yaml").is_file())
def _open_rosbag2(path: Path) -> Container:
    return Rosbag2Folder(path)


@register_format("mcap", lambda p: _is_file(p, ".mcap"))
def _open_mcap(path: Path) -> Container:
    if not _head(path, 8).startswith(MCAP_MAGIC_PREFIX):
        raise IngestError(f"{path}: not an MCAP file (bad magic)")
    try:
        return _ReaderContainer(path, _open_reader(path, ros1=False), ros1=False)
    except IngestError as err:
        return _recovered(err, lambda: recover_mcap(path, "its summary or footer is missing"))


def _recovered(err: IngestError, recover: Callable[[], Container]) -> Container:
    """A cut-off log read from its front (audit.ingest.recover); where nothing can be
    recovered, the reader's own error stands."""
    try:
        return recover()
    except Exception:  # nothing recoverable, or something stranger than a cut
        raise err from None


@register_format("db3", lambda p: _is_file(p, ".db3"))
def _open_db3(path: Path) -> Container:
    if not _head(path).startswith(SQLITE_MAGIC):
        raise IngestError(f"{path}: not an SQLite (.db3) file")

    try:  # rosbags' sqlite reader can fail with raw sqlite3 errors on a damaged file
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
            db.execute("SELECT name FROM sqlite_master").fetchall()
        missing = sqlite_pages_missing(path)  # a cut file opens, and fails past the cut
        if missing:
            raise sqlite3.DatabaseError(f"{missing} pages missing at the end")
    except (sqlite3.Error, UnicodeDecodeError) as err:  # a name in the schema not UTF-8
        why = f"SQLite cannot read it ({brief(err)})"
        error = IngestError(f"{path}: damaged SQLite file: {brief(err)}")
        return _recovered(error, lambda: recover_db3(path, why))
    return _ReaderContainer(path, _open_reader(path, ros1=False), ros1=False)


def _format_of(path: Path) -> Format | None:
    for fmt in _FORMATS.values():
        try:
            if fmt.probe(path):
                return fmt
        except OSError:
            pass
    return None


def _audit_output(folder: Path) -> bool:
    """A folder `audit` wrote (its timeline.mcap is a report, not a driving log)."""
    return (folder / "run-summary.json").is_file() or (
        (folder / "summary.json").is_file() and (folder / "findings.csv").is_file()
    )


def find_logs(paths: Sequence[Path], skip: Sequence[Path] = ()) -> list[Path]:
    """The logs the user named: each path a format reads stays as it is; a folder that no
    format reads stands for the logs under it, searched recursively in name order. A rosbag2
    folder is one log (its .mcap / .db3 files are not searched), hidden folders, audit output
    folders and the folders in `skip` (the run's own --out) are passed over. A folder with no
    log in it stays, so that opening it fails with its own line and costs only itself."""
    skipped = {os.path.realpath(p) for p in skip}
    out: list[Path] = []
    for path in paths:
        if not path.is_dir() or _format_of(path) is not None:
            out.append(path)
            continue
        found: list[Path] = []
        for root, dirs, files in os.walk(path):
            here = Path(root)
            keep = []
            for name in sorted(dirs):
                sub = here / name
                if name.startswith(".") or os.path.realpath(sub) in skipped or _audit_output(sub):
                    continue
                if _format_of(sub) is not None:
                    found.append(sub)
                else:
                    keep.append(name)
            dirs[:] = keep
            found += [here / f for f in sorted(files) if _format_of(here / f) is not None]
        out += sorted(found, key=lambda p: p.parts) or [path]
    return out


def open_container(path: Path) -> Container:
    """Open `path` with the first registered format whose probe accepts it."""
    if not path.exists():
        raise IngestError(f"{path}: no such file or folder")
    if not path.is_dir():
        require_regular(path)  # a FIFO or a device is refused before any probe reads it
    fmt = _format_of(path)
    if fmt is not None:
        return fmt.open(path)
    names = ", ".join(_FORMATS)
    if path.is_dir():
        raise IngestError(
            f"{path}: no log in this folder or under it (formats: {names}; a ROS1 .bag, a "
            "rosbag2 folder with metadata.yaml, or a bare .mcap / .db3 file)"
        )
    raise IngestError(
        f"{path}: not a log this auditor reads (formats: {names}; a ROS1 .bag, a rosbag2 "
        "folder with metadata.yaml, or a bare .mcap / .db3 file)"
    )
