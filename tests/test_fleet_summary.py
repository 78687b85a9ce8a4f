"""run-summary.json in the shape nightly tools read (issue 14, item 6): success, statistics,
a result per log, the run id and its start and end time; the keys it had before kept."""

from __future__ import annotations

import json
import re
from datetime import UTC, datetime
from pathlib import Path

from audit.config import AuditConfig
from audit.run.run_summary import RunInfo, run_summary, write_stopped_summary

ENTRIES = [
    {
        "input": "a.bag",
        "status": "ok",
        "bag": "a.bag",
        "findings": 3,
        "findings_at_or_above_threshold": 2,
        "per_rule": {"traffic_light.red_contradicted": 2, "obstacle.missed_obstacle": 1},
        "per_severity": {"error": 2, "info": 1},
    },
    {
        "input": "b.bag",
        "status": "skipped",
        "bag": "b.bag",
        "findings": 1,
        "findings_at_or_above_threshold": 0,
        "per_rule": {"traffic_light.red_contradicted": 1},
        "per_severity": {"info": 1},
        "audited_in_run": "20261220T010000000Z-abcdef",
    },
    {"input": "c.bag", "status": "failed", "error": "c.bag: cannot read", "error_type": "X"},
]


def test_the_summary_has_success_statistics_and_a_result_per_log() -> None:
    run = RunInfo(datetime(2026, 12, 21, 1, 2, 3, 456000, tzinfo=UTC), "0a1b2c")
    s = run_summary([Path(e["input"]) for e in ENTRIES], AuditConfig(), ENTRIES, run)
    assert s["run_id"] == "20261221T010203456Z-0a1b2c"
    assert s["start_time"] == "2026-12-21T01:02:03.456Z"
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z", s["end_time"])
    assert s["success"] is False and s["exit_code"] == 2
    assert s["statistics"] == {
        "evaluated_logs": 3,
        "audited": 1,
        "skipped": 1,
        "failed": 1,
        "not_audited": 0,
        "successful_logs": 1,
        "unsuccessful_logs": 2,
        "success_percent": 33.33,
        "findings": 4,
        "findings_at_or_above_threshold": 2,
        "findings_per_rule": {"obstacle.missed_obstacle": 1, "traffic_light.red_contradicted": 3},
        "findings_per_severity": {"error": 2, "info": 2},
    }
    assert [(r["log"], r["status"], r["success"]) for r in s["results"]] == [
        ("a.bag", "ok", False),
        ("b.bag", "skipped", True),
        (None, "failed", False),
    ]
    # what tests and docs read before stays
    assert s["failed"] == 1 and s["logs_with_findings"] == 1 and s["bags"] == ENTRIES
    clean = run_summary([Path("b.bag")], AuditConfig(), [ENTRIES[1]], run)
    assert clean["success"] is True and clean["exit_code"] == 0


def test_a_stopped_run_is_no_success_and_lists_what_was_not_audited(tmp_path: Path) -> None:
    logs = [Path("a.bag"), Path("b.bag")]
    s = write_stopped_summary(tmp_path, logs, AuditConfig(), [], "stopped by SIGTERM", 143)
    assert s["success"] is False and s["exit_code"] == 143
    assert s["statistics"]["not_audited"] == 2
    on_disk = json.loads((tmp_path / "run-summary.json").read_text())
    assert on_disk["run_id"] == s["run_id"] and on_disk["error"] == "stopped by SIGTERM"
    assert s["run_id"] in (tmp_path / "index.md").read_text()
