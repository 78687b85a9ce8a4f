"""`audit LOG ...` and the inspection commands (list-rules, explain, eval, list-*)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from audit.cli import command
from audit.config import (
    INVOKE_CLAIMS,
    INVOKE_MODES,
    UNCERTAINTY_KINDS,
    AuditConfig,
    InvokeConfig,
    PerceptionConfig,
    load_config,
)
from audit.config import parse_topic_overrides as _topics
from audit.errors import ConfigError

EXIT_CODES = """\
exit codes:
  0  no findings at or above the severity threshold ([report] min_severity, default warning)
  1  findings at or above the threshold in at least one log
  2  the run failed: bad input, bad config, unknown rule pack, a log that cannot be audited
     (the other logs are still audited and reported)
  130, 143  stopped by Ctrl-C or SIGTERM; run-summary.json lists the logs done before it
"""

RUN_EPILOG = (
    """\
examples:
  audit sample_bags/town_spider_200_rain.mcap
  audit logs/*.mcap --out nightly/2026-12-13 --rules traffic_light
  audit /data/drives/2026-12-13/ --jobs 2       every log under the folder
  audit robot.bag --topic ego_odometry=/husky_velocity_controller/odom
  audit town.bag --perception --invoke uncertainty

outputs, one folder per log: <out>/<log name>/
  findings.csv   one row per incident (schema: docs/findings.md)
  frames.csv     per frame and claim stream: claimed, inferred, corrected
  report.md      summary per rule and source, then every incident explained, with pictures
  summary.json   counts, evidence coverage, inputs, versions, timings, warnings
  timeline.mcap  findings and per-frame verdicts on the log's clock (a Foxglove timeline)
and <out>/run-summary.json over all logs (for nightly jobs), <out>/index.md (for people).

"""
    + EXIT_CODES
)


def _setup_run(p: argparse.ArgumentParser) -> None:
    p.epilog = RUN_EPILOG
    p.add_argument(
        "logs",
        nargs="+",
        metavar="LOG",
        type=Path,
        help="ROS1 .bag, rosbag2 folder, bare .mcap / .db3 file, or a folder of logs "
        "(searched recursively, in name order; hidden and audit output folders are skipped)",
    )
    p.add_argument(
        "--out", type=Path, default=Path("audit-out"), help="output folder (default: audit-out)"
    )
    p.add_argument("--config", type=Path, help="TOML config file (docs/config.md)")
    p.add_argument(
        "--rules",
        nargs="+",
        metavar="PACK",
        help="rule packs to run (default: all built-in; see audit list-rules)",
    )
    p.add_argument(
        "--topic",
        action="append",
        default=[],
        metavar="ROLE=NAME",
        help="remap a role of the log contract to a topic (repeatable)",
    )
    p.add_argument(
        "--perception",
        action="store_true",
        help="run the offline traffic-light model; adds claim stream offline/traffic_light",
    )
    p.add_argument(
        "--invoke",
        choices=INVOKE_MODES,
        help="reason on every frame, or only where model uncertainty passes the "
        "threshold (needs --perception)",
    )
    p.add_argument(
        "--threshold",
        metavar="dynamic|calibrated|VALUE",
        help="uncertainty threshold: 'dynamic' (a fraction of the bag's mean, the "
        "default), 'calibrated' (a quantile of the model's uncertainty on its own "
        "validation frames) or a number",
    )
    p.add_argument(
        "--uncertainty",
        choices=UNCERTAINTY_KINDS,
        help="which uncertainty --invoke uncertainty gates on ([invoke] uncertainty, default "
        "aleatoric): the paper's aleatoric or epistemic, the feature distance to the "
        "training data, or the temporal spread of the answer over neighbouring frames",
    )
    p.add_argument(
        "--invoke-claims",
        choices=INVOKE_CLAIMS,
        help="which model claims --invoke uncertainty checks ([invoke] claims, default all): "
        "'not_red' reasons only where the model says the light is not red, looking for the "
        "reds it missed, and never checks a red claim",
    )
    p.add_argument(
        "--merge-gap",
        type=float,
        metavar="SECONDS",
        help="join firings of one rule on one source at most this far apart into one "
        "finding ([report] merge_gap_s, default 1.0; 0: every silent frame splits)",
    )
    p.add_argument("--workers", type=int, help="processes for the reasoning windows")
    if p.prog == "audit run":  # `audit eval` audits its logs one by one
        p.add_argument(
            "--jobs",
            type=int,
            default=1,
            metavar="N",
            help="audit N logs at once, each in its own process (default 1; each log's "
            "reasoning then runs in one process)",
        )
    p.add_argument("--quiet", action="store_true", help="no progress output")


def _ensure_out(out: Path) -> None:
    """Create the output folder up front: an unwritable --out is one error, before any work."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"--out {out}: cannot create the output folder ({err.strerror})") from err
    if not os.access(out, os.W_OK):
        raise ConfigError(f"--out {out}: the output folder is not writable")


def _check_rule_params(cfg: AuditConfig, source: str | None = None) -> None:
    """Parameters for a pack that does not exist are a typo, not a setting to ignore (those of
    a registered pack this run does not use may stay, for the runs that do)."""
    if not cfg.rule_params:
        return
    from datalog import list_packs

    known = list(dict.fromkeys([*list_packs(), *cfg.rules]))
    for name in cfg.rule_params:
        if name not in known:
            where = f"{source}: " if source else ""
            raise ConfigError(
                f"{where}[rules.{name}]: no rule pack named {name!r}; packs: {', '.join(known)} "
                "(a pack of your own takes its parameters under the path given to --rules)"
            )


def build_config(args: argparse.Namespace) -> AuditConfig:
    """The config file, then the command-line options on top."""
    cfg = load_config(getattr(args, "config", None))
    topics = dict(cfg.topics)
    topics.update(_topics(getattr(args, "topic", []) or []))
    changes: dict[str, Any] = {"topics": topics}
    if getattr(args, "rules", None):
        changes["rules"] = tuple(args.rules)
    if getattr(args, "perception", False):
        changes["perception"] = dataclasses.replace(cfg.perception, enabled=True)
    invoke: InvokeConfig = cfg.invoke
    if getattr(args, "invoke", None):
        invoke = dataclasses.replace(invoke, mode=args.invoke)
    if getattr(args, "threshold", None):
        if args.threshold in ("dynamic", "calibrated"):
            invoke = dataclasses.replace(invoke, threshold=args.threshold)
        else:
            try:
                value = float(args.threshold)
            except ValueError:
                value = math.nan
            if math.isnan(value):
                raise ConfigError(
                    f"--threshold {args.threshold!r}: expected 'dynamic', 'calibrated' or a number"
                )
            invoke = dataclasses.replace(invoke, threshold="static", static_threshold=value)
    if getattr(args, "uncertainty", None):
        invoke = dataclasses.replace(invoke, uncertainty=args.uncertainty)
    if getattr(args, "invoke_claims", None):
        invoke = dataclasses.replace(invoke, claims=args.invoke_claims)
    changes["invoke"] = invoke
    merge_gap = getattr(args, "merge_gap", None)
    if merge_gap is not None:
        if not 0.0 <= merge_gap <= 3600.0:
            raise ConfigError(f"--merge-gap {merge_gap}: expected seconds in [0, 3600]")
        changes["report"] = dataclasses.replace(cfg.report, merge_gap_s=merge_gap)
    if getattr(args, "workers", None) is not None:
        if args.workers < 1:
            raise ConfigError("--workers must be at least 1")
        changes["workers"] = args.workers
    cfg = dataclasses.replace(cfg, **changes)
    _check_rule_params(cfg, getattr(args, "config", None))
    if cfg.invoke.mode == "uncertainty" and not cfg.perception.enabled:
        raise ConfigError("--invoke uncertainty needs model uncertainty: add --perception")
    return cfg


class _Progress:
    """Progress on stderr: a tqdm bar over the logs when stderr is a terminal, else one line
    per stage (what a nightly job's log file wants). `quiet` silences both."""

    def __init__(self, total: int, quiet: bool, out: Path = Path(".")) -> None:
        from tqdm import tqdm

        self.quiet = quiet
        self.out = out
        self.total = total
        self.index = 0
        self.name = ""
        self.t0 = time.perf_counter()
        self.bar = tqdm(
            total=total,
            unit="log",
            file=sys.stderr,
            disable=quiet or not sys.stderr.isatty(),
            dynamic_ncols=True,
        )

    def start(self, path: Path) -> None:
        if self.index:
            self.bar.update(1)
        self.index += 1
        self.name = path.name
        self.t0 = time.perf_counter()

    def __call__(self, stage: str) -> None:
        if self.quiet:
            return
        if not self.bar.disable:
            self.bar.set_postfix_str(f"{self.name}: {stage}")
            return
        print(
            f"[{self.index}/{self.total}] {self.name}: {stage} "
            f"({time.perf_counter() - self.t0:.1f} s)",
            file=sys.stderr,
            flush=True,
        )

    def finish(self, outcome: Any) -> None:
        """One line per log as it ends: its error, or (unless quiet) where its report is."""
        result = outcome.result
        if result is None:
            line = f"audit: error: {outcome.error}"
        elif self.quiet:
            return
        else:
            inputs = result.report.summary.get("inputs", {})
            audited = inputs.get("claim_sources")
            nothing = "" if audited else " (no claim stream: nothing to audit)"
            warned = len(result.report.summary.get("warnings", []))
            said = f", {warned} warning(s) in the report" if warned else ""
            line = (
                f"{outcome.path}: {len(result.findings)} finding(s) in {result.n_frames} "
                f"frames{nothing}{said} -> {self.out / result.report.bag}/report.md"
            )
        self.bar.write(line, file=sys.stderr)

    def close(self) -> None:
        if self.index:
            self.bar.update(1)
        self.bar.close()


def _write_json_atomic(path: Path, data: Any) -> None:
    _write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def _write_text(path: Path, text: str) -> None:
    from audit.atomic import write_text_atomic
    from reports.errors import ReportError

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, text)
    except OSError as err:
        raise ReportError(f"{path}: cannot write ({err})") from err


def _write_run_summary(out: Path, summary: dict[str, Any]) -> None:
    """run-summary.json for the machines and index.md, the same on one page, for people."""
    from reports.run_index import render_run_index

    _write_json_atomic(out / "run-summary.json", summary)
    _write_text(out / "index.md", render_run_index(summary, out))


@command("run", "Audit driving logs (the default: `audit LOG` is `audit run LOG`).", _setup_run)
def run(args: argparse.Namespace) -> int:
    from audit import interrupt
    from audit.errors import RunInterrupted, RunStopped
    from audit.pipeline import run_audit

    cfg = build_config(args)
    logs = _logs(args)
    if args.jobs < 1:
        raise ConfigError(f"--jobs {args.jobs}: expected 1 or more")
    _ensure_out(args.out)
    progress = _Progress(len(logs), args.quiet, args.out)
    try:
        outcomes = run_audit(logs, cfg, args.out, progress, jobs=args.jobs)
    except RunInterrupted as stop:
        # Ctrl-C or a scheduler's SIGTERM: the nightly job still learns what got done
        reason = interrupt.describe()
        _write_stopped_summary(args.out, logs, cfg, stop.outcomes, reason, interrupt.exit_code())
        raise
    except RunStopped as stop:
        # the same for every log (a config, rule pack or model problem): the run stops, and a
        # nightly job still finds its summary: the logs done before it, and the line why
        _write_stopped_summary(args.out, logs, cfg, stop.outcomes, str(stop), 2)
        raise
    finally:
        progress.close()
    bags = [_bag_entry(outcome, cfg, args.out) for outcome in outcomes]
    summary = _run_summary(logs, cfg, bags)
    _write_run_summary(args.out, summary)
    if not args.quiet and len(logs) > 1:
        print(
            f"{len(logs)} logs: {len(logs) - summary['failed']} audited "
            f"({summary['logs_with_findings']} with findings), {summary['failed']} failed "
            f"-> {args.out / 'run-summary.json'}",
            file=sys.stderr,
        )
    return int(summary["exit_code"])


def _write_stopped_summary(
    out: Path,
    logs: Sequence[Path],
    cfg: AuditConfig,
    outcomes: Sequence[Any],
    error: str,
    exit_code: int,
) -> None:
    """run-summary.json of a run that stopped, in input order: the logs done, the rest
    `not audited` (a log named twice is matched once per outcome)."""
    done: dict[Path, list[Any]] = {}
    for o in outcomes:
        done.setdefault(o.path, []).append(o)
    entries = [
        _bag_entry(done[p].pop(0), cfg, out)
        if done.get(p)
        else {"input": str(p), "status": "not audited", "error": error}
        for p in logs
    ]
    summary = _run_summary(logs, cfg, entries)
    summary.update(exit_code=exit_code, error=error)
    _write_run_summary(out, summary)


def _logs(args: argparse.Namespace) -> list[Path]:
    """The LOG arguments with each folder of logs replaced by the logs under it."""
    from audit.ingest import find_logs

    return find_logs(args.logs, skip=[args.out])


def _bag_entry(outcome: Any, cfg: AuditConfig, out: Path) -> dict[str, Any]:
    """One log's line in run-summary.json."""
    result = outcome.result
    if result is None:
        return {"input": str(outcome.path), "status": "failed", "error": outcome.error}
    return {
        "input": str(outcome.path),
        "status": "ok",
        "bag": result.report.bag,
        "output": str(out / result.report.bag),
        "findings": len(result.findings),
        "findings_at_or_above_threshold": result.count_at_or_above(cfg.report.min_severity),
        "frames": result.n_frames,
        "frames_reasoned": result.frames_reasoned,
        # the streams audited; empty: the log had nothing to audit (and a warning says so)
        "claim_sources": list(result.report.summary.get("inputs", {}).get("claim_sources", [])),
        "seconds": round(sum(result.timings_s.values()), 3),
        # what the log's summary.json warns about (a missing topic, a model out of its
        # training data): a nightly job can flag the log without opening its folder
        "warnings": list(result.report.summary.get("warnings", [])),
    }


def _run_summary(
    logs: Sequence[Path], cfg: AuditConfig, bags: list[dict[str, Any]]
) -> dict[str, Any]:
    """run-summary.json from the per-log entries (a stopped run sets its own exit code)."""
    failed = sum(b["status"] != "ok" for b in bags)
    with_findings = sum(b.get("findings_at_or_above_threshold", 0) > 0 for b in bags)
    code = 2 if failed else (1 if with_findings else 0)
    return {
        "exit_code": code,
        "logs": len(logs),
        "failed": failed,
        "logs_with_findings": with_findings,
        "min_severity": cfg.report.min_severity,
        "bags": bags,
    }


def _setup_list_rules(p: argparse.ArgumentParser) -> None:
    p.add_argument("--pack", help="only this rule pack")


@command("list-rules", "List rule packs and their rules.", _setup_list_rules)
def list_rules_cmd(args: argparse.Namespace) -> int:
    from datalog import list_packs, list_rules, load_pack

    names = [args.pack] if args.pack else list_packs()
    rules = list_rules()
    for name in names:
        pack = load_pack(name)  # a RuleError is one line and exit 2 (audit.cli.main)
        print(f"{pack.name}: {pack.description}")
        for rule in rules:
            if rule.pack == pack.name:
                print(f"  {rule.rule_id:<36} [{rule.severity}] {rule.description}")
    return 0


def _setup_explain(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "rule", metavar="RULE", help="a rule id such as traffic_light.green_contradicted"
    )


@command(
    "explain", "Explain one rule: defaults, exceptions, parameters, rule text.", _setup_explain
)
def explain_cmd(args: argparse.Namespace) -> int:
    from datalog import explain_rule

    print(explain_rule(args.rule))  # an unknown rule: RuleError, one line (audit.cli.main)
    return 0


def _setup_eval(p: argparse.ArgumentParser) -> None:
    _setup_run(p)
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
    from audit.pipeline import (
        OFFLINE_LIGHT_SOURCE,
        BagOutcome,
        audit_bag,
        audit_bag_modes,
        output_names,
        write_options,
    )
    from reports import write_reports

    cfg = build_config(args)
    args.logs = _logs(args)
    if len(args.manifest) > 1 and len(args.manifest) != len(args.logs):
        raise ConfigError(
            f"give one --manifest per LOG ({len(args.logs)}), or one for all, or none"
        )
    _ensure_out(args.out)
    progress = _Progress(len(args.logs), args.quiet, args.out)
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
    from audit.pipeline import OFFLINE_LIGHT_SOURCE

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


@command("list-models", "List registered perception models.", lambda p: None)
def list_models_cmd(args: argparse.Namespace) -> int:
    from perception import list_models

    for name in list_models():
        print(name)
    return 0


@command("list-formats", "List the log formats ingest understands.", lambda p: None)
def list_formats_cmd(args: argparse.Namespace) -> int:
    from audit.ingest import list_formats

    for name in list_formats():
        print(name)
    return 0


@command("list-writers", "List the report writers.", lambda p: None)
def list_writers_cmd(args: argparse.Namespace) -> int:
    from reports import list_writers

    for name in list_writers():
        print(name)
    return 0


__all__ = ["EXIT_CODES", "PerceptionConfig", "build_config"]
