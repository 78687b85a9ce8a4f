"""The `audit` command line (`audit.cli:main` is the console script; `python -m audit`)."""

from __future__ import annotations

from audit.cli.main import EXIT_CODES, build_parser, main
from audit.cli.registry import COMMANDS, command

__all__ = ["COMMANDS", "EXIT_CODES", "build_parser", "command", "main"]
