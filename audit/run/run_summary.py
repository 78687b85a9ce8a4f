"""What a run of many logs leaves beside their folders: `run-summary.json` for the machines
and `index.md`, the same on one page, for people; also for a run that stopped."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from audit.atomic import write_text_atomic
from audit.config import AuditConfig
from reports.errors import ReportError
from reports.run_index import render_run_index


def write_json_atomic(path: Path, data: Any) -> None:
    _write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def _write_text(path: Path, text: str) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, text)
    except OSError as err:
        raise ReportError(f"{path}: cannot write ({err})") from err


def write_run_summary(out: Path, summary: dict[str, Any]) -> None:
    """run-summary.json for the machines and index.md, the same on one page, for people."""
    write_json_atomic(out / "run-summary.json", summary)
    _write_text(out / "index.md", render_run_index(summary, out))


def write_stopped_summary(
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
        bag_entry(done[p].pop(0), cfg, out)
        if done.get(p)
        else {"input": str(p), "status": "not audited", "error": error}
        for p in logs
    ]
    summary = run_summary(logs, cfg, entries)
    summary.update(exit_code=exit_code, error=error)
    write_run_summary(out, summary)


def bag_entry(outcome: Any, cfg: AuditConfig, out: Path) -> dict[str, Any]:
    """One log's line in run-summary.json."""
    result = outcome.result
    if result is None:
        entry = {
            "input": str(outcome.path),
            "status": "failed",
            "error": outcome.error,
            # IngestError, ReportError: the log or its output; any other type: a bug or a
            # limit met, with its traceback in the log's folder for the bug report
            "error_type": outcome.error_type,
        }
        if outcome.traceback is not None:
            entry["traceback"] = str(outcome.traceback)
        return entry
    return {
        "input": str(outcome.path),
        "status": "ok",
        "bag": result.report.bag,
        "output": str(out / result.report.bag),
        "findings": len(result.findings),
        "findings_at_or_above_threshold": result.count_at_or_above(cfg.report.min_severity),
        "frames": result.n_frames,
        "frames_reasoned": result.frames_reasoned,
        "frames_claimed": result.report.summary.get("frames_claimed"),
        "frames_claimed_reasoned": result.report.summary.get("frames_claimed_reasoned"),
        # set where too few claimed frames were reasoned on: zero findings are not a clean log
        "too_few_reasoned": bool(result.report.summary.get("too_few_reasoned")),
        # the streams audited; empty: the log had nothing to audit (and a warning says so)
        "claim_sources": list(result.report.summary.get("inputs", {}).get("claim_sources", [])),
        "seconds": round(sum(result.timings_s.values()), 3),
        # what the log's summary.json warns about (a missing topic, a model out of its
        # training data): a nightly job can flag the log without opening its folder
        "warnings": list(result.report.summary.get("warnings", [])),
    }


def run_summary(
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
