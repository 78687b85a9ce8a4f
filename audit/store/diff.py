"""Run over run: which findings are new, resolved or unchanged between two runs of the store.

Two findings are the same problem when they are on the same log, from the same rule and the
same claim stream (source), and their time ranges (`start_ns`..`end_ns`, inclusive) overlap.
Each finding of run B is matched to at most one of run A, the one that overlaps it most
(ties: the earlier); what of A is left is resolved, what of B is left is new. Only logs done
in both runs (audited, or unchanged and skipped) are compared: a log that failed or was not
in one of them is listed apart, so a log that could not be read is never "all resolved".
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from audit.store import load_findings, read_table, resolve_runs

DIFF_COLUMNS = (
    "status",
    "bag",
    "rule_id",
    "source",
    "severity",
    "start_s",
    "end_s",
    "first_frame",
    "last_frame",
    "claimed",
    "inferred",
    "run_a_first_frame",
    "run_a_last_frame",
    "explanation",
)
SEVERITIES = ("info", "warning", "error")


@dataclass
class RunDiff:
    run_a: str
    run_b: str
    rows: list[dict[str, Any]] = field(default_factory=list)  # DIFF_COLUMNS, new first
    not_compared: list[tuple[str, str]] = field(default_factory=list)  # (log, why)

    def count(self, status: str) -> int:
        return sum(r["status"] == status for r in self.rows)

    def new_at_or_above(self, severity: str) -> int:
        floor = SEVERITIES.index(severity)
        return sum(
            r["status"] == "new" and SEVERITIES.index(str(r["severity"])) >= floor
            for r in self.rows
        )


def diff_runs(out: Path, run_a: str | None = None, run_b: str | None = None) -> RunDiff:
    """The diff of run A (default: the run before B) against run B (default: the latest);
    each is "latest", "latest~N" or a run id. ConfigError where the store lacks them."""
    b = resolve_runs(out, run_b or "latest")[0]
    if run_a is None:
        ids = resolve_runs(out, "all")
        if ids.index(b) == 0:
            from audit.errors import ConfigError

            raise ConfigError(f"{out}/store: run {b} is the first run; nothing to compare with")
        a = ids[ids.index(b) - 1]
    else:
        a = resolve_runs(out, run_a)[0]
    fa, fb = load_findings(out, a), load_findings(out, b)
    status_a, status_b = _log_statuses(out, a), _log_statuses(out, b)
    result = RunDiff(a, b)
    compared = {log for log, st in status_a.items() if _done(st) and _done(status_b.get(log))}
    for log in sorted(set(status_a) | set(status_b)):
        if log not in compared:
            sa, sb = status_a.get(log, "absent"), status_b.get(log, "absent")
            result.not_compared.append((log, f"run {a}: {sa}; run {b}: {sb}"))
    for key, (ga, gb) in _groups(fa, fb, compared).items():
        result.rows += _match(key, ga, gb)
    order = {"new": 0, "resolved": 1, "unchanged": 2}
    result.rows.sort(key=lambda r: (order[r["status"]], r["bag"], r["start_s"], r["rule_id"]))
    return result


def _done(status: str | None) -> bool:
    return status in ("ok", "skipped")  # audited, or unchanged since


def _log_statuses(out: Path, run: str) -> dict[str, str]:
    """log -> its status in `run` (ok, skipped, failed, not audited)."""
    logs = read_table(out, "logs", [run])
    return {
        str(rec["log"]): str(rec["status"])
        for rec in logs.to_dict("records")
        if isinstance(rec.get("log"), str)
    }


def _groups(
    fa: pd.DataFrame, fb: pd.DataFrame, logs: set[str]
) -> dict[tuple[str, str, str], tuple[list[dict[str, Any]], list[dict[str, Any]]]]:
    groups: dict[tuple[str, str, str], tuple[list[dict[str, Any]], list[dict[str, Any]]]] = {}
    for side, table in ((0, fa), (1, fb)):
        for rec in table.to_dict("records"):
            if str(rec["bag"]) not in logs:
                continue
            key = (str(rec["bag"]), str(rec["rule_id"]), str(rec["source"]))
            groups.setdefault(key, ([], []))[side].append(rec)
    return groups


def _overlap(x: dict[str, Any], y: dict[str, Any]) -> int:
    """Nanoseconds two inclusive ranges share, +1 (so touching ranges overlap); <= 0: none."""
    return min(int(x["end_ns"]), int(y["end_ns"])) - max(int(x["start_ns"]), int(y["start_ns"])) + 1


def _match(
    key: tuple[str, str, str], ga: Sequence[dict[str, Any]], gb: Sequence[dict[str, Any]]
) -> list[dict[str, Any]]:
    rows = []
    free = list(range(len(ga)))
    for fb in sorted(gb, key=lambda r: int(r["start_ns"])):
        best = max(free, key=lambda i: (_overlap(ga[i], fb), -i), default=None)
        if best is not None and _overlap(ga[best], fb) > 0:
            free.remove(best)
            rows.append(_row("unchanged", fb, ga[best]))
        else:
            rows.append(_row("new", fb, None))
    rows += [_row("resolved", ga[i], None) for i in free]
    return rows


def _row(status: str, f: dict[str, Any], before: dict[str, Any] | None) -> dict[str, Any]:
    row = {c: f.get(c) for c in DIFF_COLUMNS}
    row["status"] = status
    row["severity"] = str(f["severity"])
    row["run_a_first_frame"] = "" if before is None else int(before["first_frame"])
    row["run_a_last_frame"] = "" if before is None else int(before["last_frame"])
    if status == "resolved":
        row["run_a_first_frame"], row["run_a_last_frame"] = f["first_frame"], f["last_frame"]
    return row


def diff_csv(d: RunDiff) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\r\n")
    writer.writerow(DIFF_COLUMNS)
    for r in d.rows:
        writer.writerow(["" if r[c] is None else r[c] for c in DIFF_COLUMNS])
    return buf.getvalue()


def diff_markdown(d: RunDiff, severity: str) -> str:
    from reports.escape import md_text

    lines = [
        f"# Findings of run {md_text(d.run_b)} against run {md_text(d.run_a)}",
        "",
        f"{d.count('new')} new ({d.new_at_or_above(severity)} at or above {severity}), "
        f"{d.count('resolved')} resolved, {d.count('unchanged')} unchanged.",
    ]
    for status in ("new", "resolved", "unchanged"):
        rows = [r for r in d.rows if r["status"] == status]
        if not rows:
            continue
        lines += [
            "",
            f"## {status.capitalize()}",
            "",
            "| log | rule | source | severity | time (s) | frames | explanation |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            lines.append(
                f"| {md_text(r['bag'])} | {md_text(r['rule_id'])} | {md_text(r['source'])} "
                f"| {r['severity']} | {_num(r['start_s'])} to {_num(r['end_s'])} "
                f"| {r['first_frame']} to {r['last_frame']} | {md_text(r['explanation'])} |"
            )
    if d.not_compared:
        lines += ["", "## Not compared", ""]
        lines += [f"- {md_text(log)}: {md_text(why)}" for log, why in d.not_compared]
    return "\n".join(lines) + "\n"


def _num(v: Any) -> str:
    try:
        return f"{float(v):.1f}"
    except (TypeError, ValueError):
        return ""
