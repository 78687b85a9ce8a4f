"""Reading findings back: `audit.findings.load` is `reports.load` (findings.csv with dtypes)."""

from __future__ import annotations

from reports import load, to_findings

__all__ = ["load", "to_findings"]
