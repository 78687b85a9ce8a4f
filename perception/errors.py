"""Errors of the perception floor."""

from __future__ import annotations


class ModelError(Exception):
    """A model cannot be built, loaded or run: names the model and the file at fault."""
