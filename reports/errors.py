"""Errors of the reports floor."""

from __future__ import annotations


class ReportError(Exception):
    """A report cannot be written or read back: names the folder or file at fault."""
