"""A log's identity: the name of its output folder and its `bag` value, from that log alone.

The identity is the log's path relative to its input root: the folder named on the command
line for a log found under it (`audit /data/drives/` gives `2026-12-13+town.bag` for
`/data/drives/2026-12-13/town.bag`), the log's own name for a log named directly
(`town.bag`). The extension stays, so `clean_grid.bag` and `clean_grid.mcap` never share a
folder, and nothing depends on which other logs are in the run. The name is made
filesystem-safe and stays one-to-one: `%`, `+` and `~` are escaped (`%25`, `%2B`, `%7E`),
the folder separator becomes `+`, a backslash or NUL is escaped, a leading `.` becomes `%2E`
(dot-names are the writers' temporaries), and a name longer than `MAX_NAME_BYTES` keeps its
start and ends in `~` and 16 hex digits of its sha256.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from pathlib import Path

from audit.errors import ConfigError

MAX_NAME_BYTES = 200  # file systems allow 255; the writers add `.tmp-<32 hex>` and a dot
_ESCAPES = {"%": "%25", "+": "%2B", "~": "%7E", "\\": "%5C", "\x00": "%00"}


def _segment(part: str) -> str:
    return "".join(_ESCAPES.get(ch, ch) for ch in part)


def log_identity(path: Path, root: Path | None = None) -> str:
    """The identity of the log at `path`, found under `root` (None: named directly)."""
    rel = _relative(path, root)
    name = "+".join(_segment(p) for p in rel.parts)
    if name.startswith("."):
        name = "%2E" + name[1:]
    raw = name.encode("utf-8", "surrogateescape")
    if len(raw) > MAX_NAME_BYTES:
        digest = hashlib.sha256(raw).hexdigest()[:16]
        head = raw[: MAX_NAME_BYTES - 17].decode("utf-8", "ignore")
        name = f"{head}~{digest}"
    return name


def _relative(path: Path, root: Path | None) -> Path:
    if root is not None:
        try:
            rel = Path(os.path.relpath(path, root))
        except ValueError:  # another drive (Windows)
            rel = Path(path.name)
        if rel.parts and ".." not in rel.parts and rel != Path("."):
            return rel
    name = path.name or Path(os.path.abspath(path)).name or "log"
    return Path(name)


def find_logs_with_roots(
    args: Sequence[Path], skip: Sequence[Path] = ()
) -> list[tuple[Path, Path | None]]:
    """The logs the LOG arguments stand for (`audit.ingest.find_logs`, one argument at a
    time), each with its input root: the folder argument it was found under, or None. A log
    named twice (the same file) is kept once, where it first appears."""
    from audit.ingest import find_logs

    out: list[tuple[Path, Path | None]] = []
    seen: set[str] = set()
    for arg in args:
        for log in find_logs([arg], skip=skip):
            key = os.path.realpath(log)
            if key in seen:
                continue
            seen.add(key)
            out.append((log, arg if log != arg else None))
    return out


def identities(logs: Sequence[tuple[Path, Path | None]]) -> list[str]:
    """The identity of each log; two different logs with one identity (`a/x.bag` and
    `b/x.bag` named directly) are a ConfigError that says how to tell them apart."""
    names = [log_identity(path, root) for path, root in logs]
    first: dict[str, Path] = {}
    for (path, _root), name in zip(logs, names):
        other = first.setdefault(name, path)
        if other != path and os.path.realpath(other) != os.path.realpath(path):
            raise ConfigError(
                f"{other} and {path} would both be reported as {name!r}: name the folder "
                "that holds them both instead (audit FOLDER), so that each is named by its "
                "path under it"
            )
    return names
