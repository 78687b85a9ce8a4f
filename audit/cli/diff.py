"""`audit diff [RUN_A] [RUN_B]`: findings new, resolved and unchanged between two runs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from audit.cli.registry import command
from audit.cli.terminal import for_terminal, lines_for_terminal

DIFF_EPILOG = """\
runs: a run id (index.md lists them), "latest", or "latest~N" (N runs before the latest);
default: the last two runs of the findings store under --out; one run named: it against
the latest.

writes <out>/diffs/<RUN_A>..<RUN_B>.md and .csv (a row per finding: new, resolved or
unchanged; matched by log, rule, source and overlapping time) and prints the markdown.

exit codes:
  0  no new finding at or above the severity threshold (--min-severity, default warning)
  1  new findings at or above the threshold: a nightly job alerts on new problems only
  2  no such run, fewer than two runs, or a store that cannot be read
"""


def setup_diff(p: argparse.ArgumentParser) -> None:
    p.epilog = DIFF_EPILOG
    p.add_argument("run_a", nargs="?", metavar="RUN_A", help="the earlier run")
    p.add_argument("run_b", nargs="?", metavar="RUN_B", help="the later run (default: latest)")
    p.add_argument(
        "--out", type=Path, default=Path("audit-out"), help="the runs' output folder (audit-out)"
    )
    p.add_argument(
        "--min-severity",
        choices=("info", "warning", "error"),
        default="warning",
        help="new findings at or above it make exit code 1 (default warning)",
    )
    p.add_argument("--quiet", action="store_true", help="print only the counts line")


@command("diff", "Compare the findings of two runs: new, resolved, unchanged.", setup_diff)
def diff_cmd(args: argparse.Namespace) -> int:
    from audit.atomic import write_text_atomic
    from audit.store.diff import diff_csv, diff_markdown, diff_runs
    from reports.errors import ReportError

    run_a, run_b = args.run_a, args.run_b
    if run_b is None and run_a is not None:  # one run named: it against the latest
        run_b = "latest"
    d = diff_runs(args.out, run_a, run_b)
    text = diff_markdown(d, args.min_severity)
    folder = args.out / "diffs"
    stem = f"{d.run_a}..{d.run_b}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        write_text_atomic(folder / f"{stem}.csv", diff_csv(d))
        write_text_atomic(folder / f"{stem}.md", text)
    except OSError as err:
        raise ReportError(f"{folder}: cannot write the diff ({err})") from err
    print(for_terminal(text.splitlines()[2]) if args.quiet else lines_for_terminal(text.rstrip()))
    print(for_terminal(f"-> {folder / stem}.md, .csv"), file=sys.stderr)
    return 1 if d.new_at_or_above(args.min_severity) else 0
