"""`audit eval LOG ...`: audit logs and score their findings against manifests of injected
errors."""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from audit.cli.progress import Progress
from audit.cli.registry import command
from audit.cli.run import ensure_out, find_logs, setup_run
from audit.config import INVOKE_MODES, AuditConfig, build_config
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
    import pandas as pd

    from audit.evaluate import read_manifest, score_incidents, total_rows, write_eval
    from audit.run.claims import OFFLINE_LIGHT_SOURCE
    from audit.run.pipeline import audit_bag, audit_bag_modes, write_options
    from audit.run.runner import BagOutcome, output_names
    from reports import write_reports

    cfg = build_config(args)
    args.logs = find_logs(args)
    if len(args.manifest) > 1 and len(args.manifest) != len(args.logs):
        raise ConfigError(
            f"give one --manifest per LOG ({len(args.logs)}), or one for all, or none"
        )
    ensure_out(args.out)
    progress = Progress(len(args.logs), args.quiet, args.out)
    tables = []
    frame_rows: list[dict[str, Any]] = []
    unc_rows: list[dict[str, Any]] = []
    manifests = [
        read_manifest(_manifest_for(log, args.manifest, i)) for i, log in enumerate(args.logs)
    ]
    for log, name, manifest in zip(args.logs, output_names(args.logs), manifests):
        progress.start(log)
        if cfg.perception.enabled:  # both invocation modes from one ingest and model run
            modes = (cfg.invoke.mode, *(m for m in INVOKE_MODES if m != cfg.invoke.mode))
            runs = audit_bag_modes(log, cfg, modes, progress, bag_name=name)
            result, by_mode = runs[0], dict(zip(modes, runs, strict=True))
        else:
            result = audit_bag(log, cfg, progress, bag_name=name)
        write_reports(args.out, result.report, options=write_options(cfg))
        progress.finish(BagOutcome(log, result))
        table = score_incidents(
            result.findings,
            manifest,
            tolerance_frames=args.tolerance_frames,
            packs=cfg.rules,
            skip_sources=(OFFLINE_LIGHT_SOURCE,),
        )
        table.insert(0, "bag", result.report.bag)
        tables.append(table)
        if cfg.perception.enabled:
            rows, unc = _frame_eval(log, cfg, result, by_mode)
            frame_rows += rows
            unc_rows.append(unc)
    progress.close()
    full = pd.concat(tables, ignore_index=True)
    full = pd.concat([full, total_rows(full)], ignore_index=True)
    write_eval(args.out, full)
    print(full.to_string(index=False))
    if cfg.perception.enabled:
        from audit.evaluate import (
            f1_gain_retention,
            pooled_frame_rows,
            pooled_uncertainty_row,
            write_frame_eval,
        )

        if len(args.logs) > 1:  # and every log's frames scored as one set
            frame_rows += pooled_frame_rows(frame_rows)
            unc_rows.append(pooled_uncertainty_row(unc_rows))
        frames = pd.DataFrame(frame_rows)
        unc_table = pd.DataFrame(unc_rows)
        write_frame_eval(args.out, frames, unc_table)
        print()
        print(frames.to_string(index=False))
        print()
        print(f1_gain_retention(frames).to_string(index=False))
        print()
        print(unc_table.to_string(index=False))
    return 0


def _frame_eval(
    log: Path, cfg: AuditConfig, result: Any, by_mode: Mapping[str, Any]
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Frame-level red-light scores in both invocation modes (the paper's Tables 1 and 3)."""
    from audit.evaluate import light_frame_rows, uncertainty_split
    from audit.run.claims import OFFLINE_LIGHT_SOURCE

    rows: list[dict[str, Any]] = []
    data = result.light_eval
    if data is None or data.truth is None:
        raise ConfigError(f"{log}: frame-level evaluation needs /ground_truth/traffic_light")
    if data.offline is None:
        raise ConfigError(
            f"{log}: frame-level evaluation needs the light model's claims, and this log has "
            "no front-camera images to run it on"
        )
    for mode in INVOKE_MODES:
        run = by_mode[mode]
        rows += light_frame_rows(
            result.report.bag,
            mode,
            data.truth,
            data.offline,
            run.report.verdicts,
            OFFLINE_LIGHT_SOURCE,
            run.frames_reasoned,
        )
    wrong, right, n_wrong, n_right = uncertainty_split(data.truth, data.offline, data.uncertainty)
    unc = {
        "bag": result.report.bag,
        "uncertainty": cfg.invoke.uncertainty,
        "threshold": data.threshold,
        "mean_when_wrong": wrong,
        "mean_when_right": right,
        "frames_wrong": n_wrong,
        "frames_right": n_right,
    }
    return rows, unc
