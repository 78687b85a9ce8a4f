"""The subcommands of `audit`: a name-to-handler mapping filled by `@command`.

Each command module (`audit/cli/<command>.py`) registers its subcommands on import;
`audit.cli.main` imports them by name and builds the parser from `COMMANDS`.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

Handler = Callable[[argparse.Namespace], int]
Setup = Callable[[argparse.ArgumentParser], None]

# name -> (help, setup, handler); filled by @command as the command modules are imported
COMMANDS: dict[str, tuple[str, Setup, Handler]] = {}


def command(name: str, help: str, setup: Setup) -> Callable[[Handler], Handler]:
    """Register a subcommand; a duplicate name is a programming error."""

    def deco(fn: Handler) -> Handler:
        if name in COMMANDS:
            raise ValueError(f"duplicate command {name!r}")
        COMMANDS[name] = (help, setup, fn)
        return fn

    return deco
