"""The writer registry: a name-to-function mapping filled by `@register_writer`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from reports.errors import ReportError
from reports.model import BagReport


@dataclass(frozen=True)
class WriteOptions:
    """Knobs of the writers that are not part of the report data."""

    birdseye: bool = True  # draw img/finding_<n>.png for report.md
    max_pictures: int = 50  # at most this many pictures; the report says when it capped
    clips: bool = True  # write img/finding_<n>.gif, the seconds around each pictured finding


# A writer writes its files into `folder` (a fresh temporary folder) and returns their paths
# relative to it; write_reports() moves the whole folder into place.
Writer = Callable[[Path, BagReport, WriteOptions], list[Path]]

_WRITERS: dict[str, Writer] = {}


def register_writer(name: str) -> Callable[[Writer], Writer]:
    """Register a writer under `name`; a duplicate name is a programming error."""

    def deco(fn: Writer) -> Writer:
        if name in _WRITERS:
            raise ValueError(f"duplicate report writer {name!r}")
        _WRITERS[name] = fn
        return fn

    return deco


def list_writers() -> list[str]:
    return sorted(_WRITERS)


def get_writer(name: str) -> Writer:
    try:
        return _WRITERS[name]
    except KeyError:
        known = ", ".join(list_writers())
        raise ReportError(f"unknown report writer {name!r}; writers are: {known}") from None
