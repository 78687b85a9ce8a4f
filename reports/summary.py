"""summary.json: the pipeline's summary dict, as given, in plain JSON."""

from __future__ import annotations

import json
from pathlib import Path

from reports.model import BagReport
from reports.registry import WriteOptions, register_writer
from reports.tables import jsonable, write_text

SUMMARY_JSON = "summary.json"


@register_writer("json")
def write_summary_json(folder: Path, report: BagReport, options: WriteOptions) -> list[Path]:
    data = jsonable(dict(report.summary), f"{report.bag} summary")
    text = json.dumps(data, ensure_ascii=False, indent=2) + "\n"
    write_text(folder / SUMMARY_JSON, text)
    return [Path(SUMMARY_JSON)]
