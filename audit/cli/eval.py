"""`audit eval LOG ...`: audit logs and score their findings against manifests of injected
errors."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from audit.cli.progress import Progress
from audit.cli.registry import command
from audit.cli.run import ensure_out, find_logs, setup_run
from audit.cli.terminal import lines_for_terminal
from audit.config import build_config
from audit.errors import ConfigError


def _setup_eval(p: argparse.ArgumentParser) -> None:
    setup_run(p)
    p.epilog = (
        "Audits each LOG, then scores its findings against the injected errors listed in the\n"
        "manifest (default: <log>.manifest.csv beside the log, written by `audit simulate`).\n"
        "Writes <out>/eval.csv and <out>/eval.md.\n"
    )
    p.add_argument(
        "--manifest",
        type=Path,
        action="append",
        default=[],
        help="manifest CSV (one per LOG, in order; default: beside the log)",
    )
    p.add_argument(
        "--tolerance-frames",
        type=int,
        default=5,
        help="frames by which a finding may miss an error's range (default: 5)",
    )


def _manifest_for(log: Path, given: Sequence[Path], index: int) -> Path:
    if given:  # one for every log, or one per log (counted in eval_cmd)
        return given[0] if len(given) == 1 else given[index]
    name = log.name
    for suffix in (".bag", ".mcap", ".db3"):
        name = name.removesuffix(suffix)
    cand = log.with_name(f"{name}.manifest.csv")
    if not cand.exists():
        raise ConfigError(f"{log}: no manifest at {cand}; pass --manifest FILE")
    return cand


@command("eval", "Score findings against a manifest of injected errors.", _setup_eval)
def eval_cmd(args: argparse.Namespace) -> int:
    from audit.evaluate import evaluate_logs
    from audit.scoring.frames import f1_gain_retention

    cfg = build_config(args)
    args.logs = [log for log, _root in find_logs(args)]
    if len(args.manifest) > 1 and len(args.manifest) != len(args.logs):
        raise ConfigError(
            f"give one --manifest per LOG ({len(args.logs)}), or one for all, or none"
        )
    ensure_out(args.out)
    progress = Progress(len(args.logs), args.quiet, args.out)
    manifests = [_manifest_for(log, args.manifest, i) for i, log in enumerate(args.logs)]
    tables = evaluate_logs(
        args.logs, manifests, cfg, args.out, progress, tolerance_frames=args.tolerance_frames
    )
    progress.close()
    print(lines_for_terminal(tables.incidents.to_string(index=False)))
    if tables.frames is not None and tables.uncertainty is not None:
        print()
        print(lines_for_terminal(tables.frames.to_string(index=False)))
        print()
        print(lines_for_terminal(f1_gain_retention(tables.frames).to_string(index=False)))
        print()
        print(lines_for_terminal(tables.uncertainty.to_string(index=False)))
    return 0
