"""The findings store across nights: `<out>/store/`, Parquet through pyarrow.

One dataset of three tables, partitioned by run: every finished `audit run` adds one folder
`store/run=<run_id>/` holding `run.parquet` (one row: the run), `logs.parquet` (a row per
log: status, counts, the run that audited it) and `findings.parquet` (every finding of the
logs audited or skipped as unchanged, so each run holds the whole state of its logs).

Append-only and all or nothing: the folder is built under a temporary name beside the store
(`<out>/.store.tmp-<hex>`, locked by its writer while it lives) and renamed into place in
one step, under the store's lock; nothing is ever rewritten. A run killed at any moment
leaves the store as it was (its temporary is removed by the next run that writes), so no
findings row is ever without its run. A run stopped by Ctrl-C or SIGTERM, or by a config
error, adds nothing.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from audit.errors import ConfigError
from datalog.findings import FINDING_COLUMNS
from reports.errors import ReportError

STORE = "store"
TABLES = ("run", "logs", "findings")
_RUN_DIR = re.compile(r"run=([0-9]{8}T[0-9]{9}Z-[0-9a-f]{6})")
_INT = ("first_frame", "last_frame", "start_ns", "end_ns")
_FLOAT = ("confidence", "start_s", "end_s", "obstacle_x_m", "obstacle_y_m")
RUN_COLUMNS = (
    "run_id",
    "start_time",
    "end_time",
    "success",
    "exit_code",
    "min_severity",
    "evaluated_logs",
    "audited",
    "skipped",
    "failed",
    "not_audited",
    "findings",
    "findings_at_or_above_threshold",
)
LOG_COLUMNS = (
    "run_id",
    "log",
    "input",
    "status",
    "findings",
    "findings_at_or_above_threshold",
    "frames",
    "audited_in_run",
    "error",
)


def store_dir(out: Path) -> Path:
    return Path(out) / STORE


def append_run(out: Path, summary: Mapping[str, Any]) -> Path:
    """Add the finished run of run-summary.json `summary` to `<out>/store/`; its folder.
    ReportError (one line naming the store) where it cannot be written."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from reports.swap import clean_stale, log_lock, new_temp

    out = Path(out)
    run_id = str(summary["run_id"])
    final = store_dir(out) / f"run={run_id}"
    tables = {
        "run": pa.Table.from_pylist([_run_row(summary)], schema=_run_schema(pa)),
        "logs": pa.Table.from_pylist(
            [_log_row(run_id, b) for b in summary.get("bags", [])], schema=_log_schema(pa)
        ),
        "findings": _findings_table(pa, run_id, out, summary.get("bags", [])),
    }
    try:
        store_dir(out).mkdir(parents=True, exist_ok=True)
        with log_lock(out, STORE):
            clean_stale(out, STORE)  # what a killed writer left
            with new_temp(out, STORE) as tmp:
                for name, table in tables.items():
                    pq.write_table(table, tmp / f"{name}.parquet")
                    _fsync(tmp / f"{name}.parquet")
                if os.path.lexists(final):
                    raise ReportError(f"{final}: a run with this id is already in the store")
                os.rename(tmp, final)  # the commit: one rename, all three tables at once
                _fsync_dir(store_dir(out))
    except OSError as err:
        raise ReportError(f"{store_dir(out)}: cannot add run {run_id} ({err})") from err
    return final


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _run_schema(pa: Any) -> Any:
    ints = {"exit_code", "evaluated_logs", "audited", "skipped", "failed", "not_audited"}
    ints |= {"findings", "findings_at_or_above_threshold"}
    fields = []
    for col in RUN_COLUMNS:
        kind = pa.int64() if col in ints else pa.bool_() if col == "success" else pa.string()
        fields.append(pa.field(col, kind))
    return pa.schema(fields)


def _log_schema(pa: Any) -> Any:
    ints = {"findings", "findings_at_or_above_threshold", "frames"}
    return pa.schema([pa.field(c, pa.int64() if c in ints else pa.string()) for c in LOG_COLUMNS])


def _findings_schema(pa: Any) -> Any:
    fields = [pa.field("run_id", pa.string()), pa.field("input", pa.string())]
    for col in FINDING_COLUMNS:
        kind = pa.int64() if col in _INT else pa.float64() if col in _FLOAT else pa.string()
        fields.append(pa.field(col, kind))
    return pa.schema(fields)


def _run_row(summary: Mapping[str, Any]) -> dict[str, Any]:
    stats = summary.get("statistics", {})
    row = {c: stats.get(c) for c in RUN_COLUMNS}
    row.update(
        run_id=summary["run_id"],
        start_time=summary.get("start_time"),
        end_time=summary.get("end_time"),
        success=bool(summary.get("success")),
        exit_code=summary.get("exit_code"),
        min_severity=summary.get("min_severity"),
    )
    row["evaluated_logs"] = stats.get("evaluated_logs")
    return row


def _log_row(run_id: str, b: Mapping[str, Any]) -> dict[str, Any]:
    row = {c: b.get(c) for c in LOG_COLUMNS}
    row.update(run_id=run_id, log=b.get("bag"), error=b.get("error", ""))
    row["audited_in_run"] = b.get("audited_in_run", run_id if b.get("status") == "ok" else None)
    return row


def _findings_table(pa: Any, run_id: str, out: Path, bags: Sequence[Mapping[str, Any]]) -> Any:
    from reports import load

    rows: list[dict[str, Any]] = []
    for b in bags:
        if b.get("status") not in ("ok", "skipped") or not b.get("bag"):
            continue
        table = load(out / str(b["bag"]))
        for rec in table.to_dict("records"):
            row: dict[str, Any] = {"run_id": run_id, "input": b.get("input")}
            for col in FINDING_COLUMNS:
                v = rec[col]
                if col == "chain":
                    v = " > ".join(v)
                elif col == "evidence":
                    v = json.dumps(v, separators=(",", ":"))
                elif col in _INT:
                    v = int(v)
                elif col in _FLOAT:
                    v = None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)
                else:
                    v = str(v)
                row[col] = v
            rows.append(row)
    return pa.Table.from_pylist(rows, schema=_findings_schema(pa))


def run_ids(out: Path) -> list[str]:
    """The runs in the store, oldest first (a run id starts with its start time)."""
    folder = store_dir(out)
    if not folder.is_dir():
        return []
    found = []
    for entry in folder.iterdir():
        m = _RUN_DIR.fullmatch(entry.name)
        if m and entry.is_dir() and all((entry / f"{t}.parquet").is_file() for t in TABLES):
            found.append(m.group(1))
    return sorted(found)


def resolve_runs(out: Path, run: str) -> list[str]:
    """`run`: "latest", "all", a run id, or "latest~N" (N runs before the latest)."""
    ids = run_ids(out)
    if not ids:
        raise ConfigError(f"{store_dir(out)}: no run in the store (audit some logs into {out})")
    if run == "all":
        return ids
    m = re.fullmatch(r"latest(?:~([0-9]+))?", run)
    if m:
        back = int(m.group(1) or 0)
        if back >= len(ids):
            raise ConfigError(f"{store_dir(out)}: {run}: the store holds {len(ids)} run(s)")
        return [ids[-1 - back]]
    if run in ids:
        return [run]
    raise ConfigError(
        f"{store_dir(out)}: no run {run!r}; runs: {', '.join(ids[-5:])}"
        + (" (the last 5)" if len(ids) > 5 else "")
    )


def read_table(out: Path, table: str, runs: Sequence[str]) -> pd.DataFrame:
    """One table of the store over `runs`, as pandas (pyarrow's types)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = []
    for run_id in runs:
        path = store_dir(out) / f"run={run_id}" / f"{table}.parquet"
        try:
            parts.append(pq.read_table(path))
        except (OSError, pa.ArrowException) as err:
            raise ReportError(f"{path}: cannot read ({err})") from err
    return pa.concat_tables(parts).to_pandas() if parts else pd.DataFrame()


def load_findings(out: Path, run: str = "latest") -> pd.DataFrame:
    """The findings of `run` with the dtypes of `reports.load`, plus `run_id` and `input`."""
    from reports.tables import SEVERITY_DTYPE

    raw = read_table(out, "findings", resolve_runs(out, run))
    table = pd.DataFrame(index=pd.RangeIndex(len(raw)))
    for col in ("run_id", "input", *FINDING_COLUMNS):
        values = raw[col] if col in raw else pd.Series([], dtype=object)
        if col in _INT:
            table[col] = values.astype("int64")
        elif col in _FLOAT:
            table[col] = values.astype("float64")
        elif col == "severity":
            table[col] = pd.Categorical(list(values), dtype=SEVERITY_DTYPE)
        elif col == "chain":
            chains = [tuple(v.split(" > ")) if v else () for v in values]
            table[col] = pd.Series(chains, dtype=object)
        elif col == "evidence":
            table[col] = pd.Series([json.loads(v) if v else {} for v in values], dtype=object)
        else:
            table[col] = pd.array(list(values), dtype="string")
    return table
