"""Commonsense Audit: a data-quality auditor for autonomous-driving logs."""

from __future__ import annotations

__version__ = "0.1.0"
