"""Imports every module that registers a subcommand (see audit.cli.command)."""

from __future__ import annotations

import importlib

# Modules that register subcommands; a module not yet present is skipped.
_MODULES = ("audit.run_command", "audit.sim.command", "audit.train_command")

for _name in _MODULES:
    try:
        importlib.import_module(_name)
    except ModuleNotFoundError as _err:
        if _err.name != _name:
            raise
