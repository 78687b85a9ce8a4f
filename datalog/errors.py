"""Errors of the reasoning floor."""

from __future__ import annotations


class RuleError(Exception):
    """A rule pack cannot be loaded or run: names the pack, the rule and what is wrong."""
