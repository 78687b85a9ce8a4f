"""Ingest: logs in, plain tables out (the only code that reads rosbags)."""

from __future__ import annotations

from audit.ingest.formats import find_logs, list_formats, register_format
from audit.ingest.read import read_log

__all__ = ["find_logs", "list_formats", "read_log", "register_format"]
