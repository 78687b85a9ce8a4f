"""Findings to files: CSV, markdown, JSON. Never recomputes anything."""

from __future__ import annotations

from reports.errors import ReportError
from reports.model import BagReport, BoxKind, Scene, SceneBox, summary_counts
from reports.registry import WriteOptions, list_writers, register_writer
from reports.tables import FRAME_COLUMNS, load, to_findings
from reports.write import write_reports

__all__ = [
    "FRAME_COLUMNS",
    "BagReport",
    "BoxKind",
    "ReportError",
    "Scene",
    "SceneBox",
    "WriteOptions",
    "list_writers",
    "load",
    "register_writer",
    "summary_counts",
    "to_findings",
    "write_reports",
]
