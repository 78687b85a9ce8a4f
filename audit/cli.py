"""The `audit` command line: thin over the library.

`audit LOG [LOG ...]` audits logs; every other verb is a subcommand (`audit simulate`,
`audit list-rules`, ...). Subcommands register themselves with `@command`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from audit import interrupt
from audit.errors import one_line_errors

Handler = Callable[[argparse.Namespace], int]
Setup = Callable[[argparse.ArgumentParser], None]

# name -> (help, setup, handler); filled by @command below and by modules imported in _load
COMMANDS: dict[str, tuple[str, Setup, Handler]] = {}


def command(name: str, help: str, setup: Setup) -> Callable[[Handler], Handler]:
    """Register a subcommand; a duplicate name is a programming error."""

    def deco(fn: Handler) -> Handler:
        if name in COMMANDS:
            raise ValueError(f"duplicate command {name!r}")
        COMMANDS[name] = (help, setup, fn)
        return fn

    return deco


def _load_commands() -> None:
    # Each module registers its subcommands on import.
    import audit.commands  # noqa: F401


def build_parser() -> argparse.ArgumentParser:
    _load_commands()
    from audit.run_command import EXIT_CODES

    parser = argparse.ArgumentParser(
        prog="audit",
        usage="audit LOG [LOG ...] [options]\n       audit COMMAND [options]",
        description=(
            "Audit autonomous-driving logs with commonsense reasoning: the behaviour of the\n"
            "other road users is checked against traffic-light and object claims, and every\n"
            "inconsistency is reported with an explanation. `audit run --help` lists the\n"
            "options of an audit."
        ),
        epilog=(
            "examples:\n"
            "  audit sample_bags/town_grid_100.bag\n"
            "  audit logs/*.mcap --out nightly/ --rules traffic_light\n"
            "  audit eval sample_bags/town_grid_100.bag\n"
            "  audit simulate --scenario obstacle --out deer.bag --obstacle animal\n\n" + EXIT_CODES
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    from audit import __version__

    parser.add_argument("--version", action="version", version=f"commonsense-audit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help_text, setup, handler) in COMMANDS.items():
        p = sub.add_parser(
            name,
            # Without it argparse builds the prog from the custom usage above
            # ("audit COMMAND [options] train").
            prog=f"audit {name}",
            help=help_text,
            description=help_text,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        setup(p)
        p.set_defaults(func=handler)
    return parser


_TOP_LEVEL = ("-h", "--help", "--version")  # options of `audit` itself, not of `audit run`


def main(argv: list[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    # `audit LOG ...` is short for `audit run LOG ...`
    if args_list and args_list[0] not in COMMANDS and args_list[0] not in _TOP_LEVEL:
        args_list.insert(0, "run")
    if not args_list:
        parser.print_help()
        return 2
    args = parser.parse_args(args_list)
    restore = interrupt.install()
    try:
        return int(args.func(args))
    except Exception as err:
        if not isinstance(err, one_line_errors()):
            raise
        print(f"audit: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"audit: {interrupt.describe()}", file=sys.stderr)
        return interrupt.exit_code()
    finally:
        restore()
