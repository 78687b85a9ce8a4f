"""The `audit` command line: thin over the library.

`audit LOG [LOG ...]` audits logs; every other verb is a subcommand (`audit simulate`,
`audit list-rules`, ...). Subcommands register themselves with `@command`
(`audit.cli.registry`) in the modules of `COMMAND_MODULES`.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from audit.cli.registry import COMMANDS
from audit.cli.terminal import for_terminal
from audit.errors import one_line_errors
from audit.run import interrupt

EXIT_CODES = """\
exit codes:
  0  no findings at or above the severity threshold ([report] min_severity, default warning)
  1  findings at or above the threshold in at least one log
  2  the run failed: bad input, bad config, unknown rule pack, a log that cannot be audited
     (the other logs are still audited and reported)
  130, 143  stopped by Ctrl-C or SIGTERM; run-summary.json lists the logs done before it
  141  the reader of the output went away (`audit explain RULE | head -2`): it stops quietly
"""
EXIT_PIPE = 128 + 13  # what a shell reports for a command that SIGPIPE stopped

# The modules that register subcommands (audit.cli.registry.command), imported by name: the
# entry point lists its commands as data and no command module imports back into it.
COMMAND_MODULES = (
    "audit.cli.run",
    "audit.cli.inspect",
    "audit.cli.eval",
    "audit.cli.simulate",
    "audit.cli.train",
    "audit.cli.diff",
)
# the order `audit --help` lists the commands in (any other command follows, as registered)
LISTED = (
    "run",
    "diff",
    "list-rules",
    "explain",
    "eval",
    "list-models",
    "list-formats",
    "list-writers",
    "simulate",
    "train",
)


def _load_commands() -> None:
    for name in COMMAND_MODULES:
        importlib.import_module(name)


def _listed(name: str) -> int:
    return LISTED.index(name) if name in LISTED else len(LISTED)


def build_parser() -> argparse.ArgumentParser:
    _load_commands()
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
    for name in sorted(COMMANDS, key=_listed):
        help_text, setup, handler = COMMANDS[name]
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
    try:
        return _main(argv)
    except BrokenPipeError:
        # `audit explain RULE | head -2`: the reader has what it wanted; no traceback
        _silence_stdout()
        return EXIT_PIPE


def _main(argv: list[str] | None) -> int:
    # first: a SIGTERM in the first seconds ends the run like a later one (exit 143, and for
    # `audit run` its run-summary.json); while the parser is built it only sets a flag
    restore = interrupt.install()
    args: argparse.Namespace | None = None
    try:
        with interrupt.deferred():
            args_list = list(sys.argv[1:] if argv is None else argv)
            parser = build_parser()
            # `audit LOG ...` is short for `audit run LOG ...`
            if args_list and args_list[0] not in COMMANDS and args_list[0] not in _TOP_LEVEL:
                args_list.insert(0, "run")
            if not args_list:
                parser.print_help()
                return 2
            try:
                args = parser.parse_args(args_list)  # --help prints, then raises SystemExit
            finally:
                sys.stdout.flush()  # a closed pipe shows here, for main, not at exit
        if interrupt.requested():
            raise KeyboardInterrupt
        code = int(args.func(args))
        sys.stdout.flush()
        return code
    except Exception as err:
        if not isinstance(err, one_line_errors()):
            raise
        print(f"audit: error: {for_terminal(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # a stop the command did not record itself (before the parser was done, or between
        # there and the command's own handling) is recorded here: `audit run` still leaves
        # its run-summary.json
        on_stop = getattr(args, "on_early_stop", None)
        if on_stop is not None and not getattr(args, "stop_recorded", False):
            with interrupt.deferred():
                on_stop(args)
        print(f"audit: {interrupt.describe()}", file=sys.stderr)
        return interrupt.exit_code()
    finally:
        restore()


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's flush at exit cannot raise the
    same BrokenPipeError again (Python docs, "Note on SIGPIPE")."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # a stdout with no file descriptor (a test's capture)
        pass
