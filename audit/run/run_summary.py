"""What a run of many logs leaves beside their folders: `run-summary.json` for the machines
and `index.md`, the same on one page, for people; also for a run that stopped.

run-summary.json has the shape nightly data-quality tools read (Great Expectations'
validation result, Soda's scan result): an overall `success`, `statistics`, one entry of
`results` per log, the run id and its start and end time (docs/findings.md).
"""

from __future__ import annotations

import json
import secrets
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from audit.atomic import write_text_atomic
from audit.config import AuditConfig
from reports.errors import ReportError
from reports.run_index import render_run_index


@dataclass(frozen=True)
class RunInfo:
    """One run: its id (its start time, UTC, and 6 random hex digits: sortable and unique
    among runs into one folder) and when it started."""

    started: datetime = field(default_factory=lambda: datetime.now(UTC))
    token: str = field(default_factory=lambda: secrets.token_hex(3))

    @property
    def run_id(self) -> str:
        return f"{self.started:%Y%m%dT%H%M%S}{self.started.microsecond // 1000:03d}Z-{self.token}"


def iso_time(when: datetime) -> str:
    """ISO 8601 in UTC to the millisecond: 2026-12-21T18:30:00.123Z."""
    return when.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%S.") + f"{when.microsecond // 1000:03d}Z"


def write_json_atomic(path: Path, data: Any) -> None:
    _write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def _write_text(path: Path, text: str) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, text)
    except OSError as err:
        raise ReportError(f"{path}: cannot write ({err})") from err


def write_run_summary(out: Path, summary: dict[str, Any]) -> None:
    """run-summary.json for the machines and index.md, the same on one page, for people
    (with the runs of the findings store, newest first)."""
    write_json_atomic(out / "run-summary.json", summary)
    _write_text(out / "index.md", render_run_index(summary, out, store_runs(out)))


RUNS_LISTED = 30  # index.md lists this many of the store's runs, newest first


def store_runs(out: Path) -> list[dict[str, Any]]:
    """The store's last runs, newest first (empty where there is no store or it cannot be
    read: the page is still written)."""
    from audit.errors import ConfigError
    from audit.store import read_table, run_ids

    try:
        ids = run_ids(out)[-RUNS_LISTED:]
        if not ids:
            return []
        table = read_table(out, "run", ids)
    except (ConfigError, ReportError):
        return []
    rows: list[dict[str, Any]] = table.to_dict("records")
    return rows[::-1]


def write_stopped_summary(
    out: Path,
    logs: Sequence[Path],
    cfg: AuditConfig,
    outcomes: Sequence[Any],
    error: str,
    exit_code: int,
    run: RunInfo | None = None,
) -> dict[str, Any]:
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
    summary = run_summary(logs, cfg, entries, run, exit_code=exit_code)
    summary.update(error=error)
    write_run_summary(out, summary)
    return summary


def bag_entry(outcome: Any, cfg: AuditConfig, out: Path) -> dict[str, Any]:
    """One log's line in run-summary.json."""
    record = getattr(outcome, "skipped", None)
    if record is not None:  # unchanged since the run that audited it: its entry of then
        entry = dict(record["entry"])
        entry.update(
            input=str(outcome.path),
            status="skipped",
            output=str(out / str(entry.get("bag", ""))),
            audited_in_run=record.get("run_id", ""),
        )
        return entry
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
    severities = Counter(str(f.severity) for f in result.findings)
    return {
        "input": str(outcome.path),
        "status": "ok",
        "bag": result.report.bag,
        "per_rule": dict(sorted(Counter(f.rule_id for f in result.findings).items())),
        "per_severity": dict(sorted(severities.items())),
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


DONE = ("ok", "skipped")  # a log whose findings are known: audited now, or unchanged since


def run_summary(
    logs: Sequence[Path],
    cfg: AuditConfig,
    bags: list[dict[str, Any]],
    run: RunInfo | None = None,
    *,
    exit_code: int | None = None,
) -> dict[str, Any]:
    """run-summary.json from the per-log entries (a stopped run sets its own exit code)."""
    run = run or RunInfo()
    failed = sum(b["status"] not in DONE for b in bags)
    with_findings = sum(b.get("findings_at_or_above_threshold", 0) > 0 for b in bags)
    code = 2 if failed else (1 if with_findings else 0)
    if exit_code is not None:
        code = exit_code
    per_rule: Counter[str] = Counter()
    per_severity: Counter[str] = Counter()
    for b in bags:
        per_rule.update(b.get("per_rule", {}))
        per_severity.update(b.get("per_severity", {}))
    results = [_result(b) for b in bags]
    good = sum(r["success"] for r in results)
    statuses = Counter(b["status"] for b in bags)
    return {
        "run_id": run.run_id,
        "start_time": iso_time(run.started),
        "end_time": iso_time(datetime.now(UTC)),
        # the nightly tools' verdict: every log audited (or unchanged) and none with findings
        # at or above the threshold; exit_code says the same for a shell
        "success": code == 0,
        "statistics": {
            "evaluated_logs": len(bags),
            "audited": statuses["ok"],
            "skipped": statuses["skipped"],
            "failed": statuses["failed"],
            "not_audited": statuses["not audited"],
            "successful_logs": good,
            "unsuccessful_logs": len(results) - good,
            "success_percent": round(100.0 * good / len(results), 2) if results else 100.0,
            "findings": sum(int(b.get("findings", 0)) for b in bags),
            "findings_at_or_above_threshold": sum(
                int(b.get("findings_at_or_above_threshold", 0)) for b in bags
            ),
            "findings_per_rule": dict(sorted(per_rule.items())),
            "findings_per_severity": dict(sorted(per_severity.items())),
        },
        "results": results,
        "exit_code": code,
        "logs": len(logs),
        "failed": failed,
        "logs_with_findings": with_findings,
        "min_severity": cfg.report.min_severity,
        "bags": bags,
    }


def _result(b: dict[str, Any]) -> dict[str, Any]:
    """One log's verdict in `results`: done, and no finding at or above the threshold."""
    done = b["status"] in DONE
    return {
        "log": b.get("bag"),
        "input": b["input"],
        "status": b["status"],
        "success": done and b.get("findings_at_or_above_threshold", 0) == 0,
        "findings": b.get("findings"),
        "findings_at_or_above_threshold": b.get("findings_at_or_above_threshold"),
        "error": b.get("error", ""),
    }
