"""timeline.mcap: the findings and the per-frame verdicts on the log's own clock, for Foxglove.

Two JSON channels (MCAP `message_encoding` "json", schemas in `jsonschema`), every message
stamped with the log's time (`log_time` = `publish_time` = the ego odometry stamp):

- `/audit/findings`, schema `foxglove.Log` (Foxglove's Log panel lists them and marks them on
  the timeline): one message at each finding's first frame; `level` from its severity
  (info 2, warning 3, error 4), `name` "<rule_id> on <source>", `message` the explanation
  with its frame span, `file` the bag name.
- `/audit/verdicts`, schema `commonsense_audit.FrameVerdict`: one message per frame and claim
  stream, as frames.csv (claimed, inferred, corrected, and `corrected_differs`), for a State
  Transitions or Plot panel.

The stamps are the log's own, so the timeline lines up with the log's topics. The file is
deterministic: the same report gives the same bytes. Tested by reading it back with the mcap
reader; not yet opened in Foxglove itself (none on the development machine).
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

from datalog.vocab import Severity
from reports.errors import ReportError
from reports.model import BagReport
from reports.registry import WriteOptions, register_writer
from reports.tables import jsonable

TIMELINE_MCAP = "timeline.mcap"
FINDINGS_TOPIC = "/audit/findings"
VERDICTS_TOPIC = "/audit/verdicts"
LOG_LEVEL = {Severity.INFO: 2, Severity.WARNING: 3, Severity.ERROR: 4}  # foxglove.LogLevel

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
LOG_SCHEMA: dict[str, Any] = {  # foxglove.Log (foxglove-sdk schemas/jsonschema/Log.json)
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "Timestamp of log message"},
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [
                {"title": t, "const": i}
                for i, t in enumerate(("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))
            ],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
}
VERDICT_SCHEMA: dict[str, Any] = {
    "title": "commonsense_audit.FrameVerdict",
    "description": "One frame of one claim stream: claimed, inferred by the rules, corrected",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame": {"type": "integer", "minimum": 0},
        "source": {"type": "string"},
        "claimed": {"type": "string"},
        "inferred": {"type": "string", "description": "empty where no rule applies"},
        "corrected": {"type": "string"},
        "corrected_differs": {"type": "boolean"},
    },
}


def _time(ns: int) -> dict[str, int]:
    if ns < 0:
        raise ReportError(f"time stamp {ns} ns is before 1970: MCAP log times are unsigned")
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _json(data: dict[str, Any], what: str) -> bytes:
    return json.dumps(jsonable(data, what), ensure_ascii=False, separators=(",", ":")).encode()


def timeline_bytes(report: BagReport) -> bytes:
    """The MCAP file of `report` (see the module doc)."""
    from mcap.writer import CompressionType, Writer  # local: only this writer needs it

    stream = io.BytesIO()
    writer = Writer(stream, compression=CompressionType.ZSTD)
    writer.start(profile="", library="commonsense-audit")
    log_schema = writer.register_schema("foxglove.Log", "jsonschema", _json(LOG_SCHEMA, "schema"))
    verdict_schema = writer.register_schema(
        "commonsense_audit.FrameVerdict", "jsonschema", _json(VERDICT_SCHEMA, "schema")
    )
    findings = writer.register_channel(FINDINGS_TOPIC, "json", log_schema)
    verdicts = writer.register_channel(VERDICTS_TOPIC, "json", verdict_schema)
    messages: list[tuple[int, int, int, bytes]] = []  # (time, channel, order, data)
    for i, f in enumerate(report.findings):
        span = f"frames {f.first_frame}-{f.last_frame}, confidence {f.confidence:.2f}"
        msg = {
            "timestamp": _time(f.start_ns),
            "level": LOG_LEVEL.get(Severity(f.severity), 0),
            "message": f"{f.explanation} ({span})",
            "name": f"{f.rule_id} on {f.source}",
            "file": report.bag,
            "line": 0,
        }
        messages.append((f.start_ns, findings, i, _json(msg, f"finding {i}")))
    for i, v in enumerate(report.verdicts):
        msg = {
            "timestamp": _time(v.stamp_ns),
            "frame": v.frame,
            "source": v.source,
            "claimed": v.claimed,
            "inferred": v.inferred,
            "corrected": v.corrected,
            "corrected_differs": v.corrected != v.claimed,
        }
        messages.append((v.stamp_ns, verdicts, i, _json(msg, f"verdict {i}")))
    sequence = {findings: 0, verdicts: 0}
    for stamp, channel, _order, data in sorted(messages, key=lambda m: m[:3]):
        sequence[channel] += 1
        writer.add_message(channel, stamp, data, stamp, sequence=sequence[channel])
    writer.finish()  # type: ignore[no-untyped-call]  # mcap 1.6 leaves it unannotated
    return stream.getvalue()


@register_writer("timeline")
def write_timeline(folder: Path, report: BagReport, options: WriteOptions) -> list[Path]:
    data = timeline_bytes(report)
    try:
        (folder / TIMELINE_MCAP).write_bytes(data)  # folder is write_reports' temporary one
    except OSError as err:
        raise ReportError(f"{folder / TIMELINE_MCAP}: cannot write ({err})") from err
    return [Path(TIMELINE_MCAP)]
