"""findings.csv and frames.csv: writing them, and reading findings.csv back with its dtypes.

The findings.csv schema is documented in docs/findings.md and is stable: the columns are
exactly `datalog.findings.FINDING_COLUMNS`, in that order; `chain` joins the sub-rules with
" > "; `evidence` is compact JSON.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import pandas as pd

from datalog.findings import FINDING_COLUMNS, FINDING_COLUMNS_V1, Finding, FrameVerdict
from datalog.vocab import Severity
from reports.errors import ReportError
from reports.model import BagReport
from reports.registry import WriteOptions, register_writer

FINDINGS_CSV = "findings.csv"
FRAMES_CSV = "frames.csv"
CHAIN_SEP = " > "
FRAME_COLUMNS: tuple[str, ...] = (
    "frame",
    "stamp_ns",
    "source",
    "claimed",
    "inferred",
    "corrected",
    "time_s",
    "reasoned",
    "light_id",
    "objects",
    "obstacle_x_m",
    "obstacle_y_m",
)

_INT_COLUMNS = ("first_frame", "last_frame", "start_ns", "end_ns")
_STRING_COLUMNS = ("bag", "rule_id", "source", "claimed", "inferred", "explanation", "light_id")
# float columns that are empty where a finding has no value (NaN when read back)
_OPTIONAL_FLOATS = ("start_s", "end_s", "obstacle_x_m", "obstacle_y_m")
SEVERITY_DTYPE = pd.CategoricalDtype([s.value for s in Severity], ordered=True)


def jsonable(value: object, where: str) -> object:
    """`value` as plain JSON types: tuples to lists, numpy scalars to Python, NaN/inf to None.

    Non-finite floats have no JSON spelling; they are written as null (docs/findings.md).
    """
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        out: dict[str, object] = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise ReportError(f"{where}: evidence key {key!r} is not a string")
            out[key] = jsonable(item, f"{where}.{key}")
        return out
    if isinstance(value, list | tuple):
        return [jsonable(item, where) for item in value]
    item_fn = getattr(value, "item", None)  # numpy scalars
    if callable(item_fn) and getattr(value, "shape", None) == ():
        return jsonable(item_fn(), where)
    tolist = getattr(value, "tolist", None)  # numpy arrays
    if callable(tolist):
        return jsonable(tolist(), where)
    raise ReportError(f"{where}: {type(value).__name__} value {value!r} is not JSON-able")


def compact_json(value: object, where: str) -> str:
    return json.dumps(jsonable(value, where), ensure_ascii=False, separators=(",", ":"))


def _chain_text(chain: Sequence[str], where: str) -> str:
    for step in chain:
        if not step or CHAIN_SEP in step or step != step.strip():
            raise ReportError(
                f"{where}: chain step {step!r} must be non-empty, unpadded and not contain "
                f"{CHAIN_SEP!r}"
            )
    return CHAIN_SEP.join(chain)


def _optional_float(value: float | None) -> str:
    return "" if value is None else repr(float(value))


def finding_row(f: Finding, where: str) -> list[str]:
    """One findings.csv row, in FINDING_COLUMNS order."""
    values: dict[str, str] = {
        "bag": f.bag,
        "rule_id": f.rule_id,
        "source": f.source,
        "first_frame": str(int(f.first_frame)),
        "last_frame": str(int(f.last_frame)),
        "start_ns": str(int(f.start_ns)),
        "end_ns": str(int(f.end_ns)),
        "claimed": str(f.claimed),
        "inferred": str(f.inferred),
        "confidence": repr(float(f.confidence)),  # repr: the float reads back bit-exact
        "severity": Severity(f.severity).value,
        "explanation": f.explanation,
        "chain": _chain_text(f.chain, where),
        "evidence": compact_json(f.evidence, f"{where} evidence"),
        "start_s": _optional_float(f.start_s),
        "end_s": _optional_float(f.end_s),
        "light_id": f.light_id,
        "obstacle_x_m": _optional_float(f.obstacle_x_m),
        "obstacle_y_m": _optional_float(f.obstacle_y_m),
    }
    return [values[c] for c in FINDING_COLUMNS]


def _optional_int(value: int | None) -> str:
    return "" if value is None else str(int(value))


def frame_row(v: FrameVerdict) -> list[str]:
    """One frames.csv row, in FRAME_COLUMNS order."""
    return [
        str(int(v.frame)),
        str(int(v.stamp_ns)),
        v.source,
        v.claimed,
        v.inferred,
        v.corrected,
        "" if v.time_s is None else f"{v.time_s:.3f}",
        "1" if v.reasoned else "0",
        _optional_int(v.light_id),
        _optional_int(v.objects),
        _optional_float(v.obstacle_x_m),
        _optional_float(v.obstacle_y_m),
    ]


def _csv_text(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    buf = io.StringIO(newline="")
    # RFC 4180 line ends: with "\r\n" as terminator the csv module quotes every field holding
    # a "\r" or "\n" (with "\n" alone a bare "\r" would go unquoted and split the record).
    writer = csv.writer(buf, lineterminator="\r\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue()


def findings_csv_text(findings: Sequence[Finding]) -> str:
    rows = [finding_row(f, f"finding {i} ({f.rule_id})") for i, f in enumerate(findings)]
    return _csv_text(FINDING_COLUMNS, rows)


def write_text(path: Path, text: str) -> None:
    try:
        path.write_text(text, encoding="utf-8", newline="")
    except OSError as err:
        raise ReportError(f"{path}: cannot write ({err})") from err


@register_writer("csv")
def write_findings_csv(folder: Path, report: BagReport, options: WriteOptions) -> list[Path]:
    """findings.csv: one row per incident."""
    write_text(folder / FINDINGS_CSV, findings_csv_text(report.findings))
    return [Path(FINDINGS_CSV)]


@register_writer("frames")
def write_frames_csv(folder: Path, report: BagReport, options: WriteOptions) -> list[Path]:
    """frames.csv: per frame and claim stream, the claim, the inference and the correction
    (every frame of every audited claim stream; columns in docs/findings.md)."""
    rows = (frame_row(v) for v in report.verdicts)
    write_text(folder / FRAMES_CSV, _csv_text(FRAME_COLUMNS, rows))
    return [Path(FRAMES_CSV)]


# --- reading back -------------------------------------------------------------------------


def _findings_files(folder: Path) -> list[Path]:
    if (folder / FINDINGS_CSV).is_file():
        return [folder / FINDINGS_CSV]
    if not folder.is_dir():
        raise ReportError(f"{folder}: no such report folder")
    # a parent of bag folders; dot-folders are write_reports() temporaries
    files = sorted(
        p / FINDINGS_CSV
        for p in folder.iterdir()
        if p.is_dir() and not p.name.startswith(".") and (p / FINDINGS_CSV).is_file()
    )
    if not files:
        raise ReportError(f"{folder}: no {FINDINGS_CSV} here nor in any bag folder below it")
    return files


def _parse_evidence(text: str, where: str) -> dict[str, object]:
    if text == "":
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise ReportError(f"{where}: evidence is not JSON ({err})") from err
    if not isinstance(value, dict):
        raise ReportError(f"{where}: evidence must be a JSON object, got {text[:40]!r}")
    return value


def _read_one(path: Path) -> pd.DataFrame:
    try:
        with path.open(encoding="utf-8", newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise ReportError(f"{path}: cannot read ({err})") from err
    header = tuple(rows[0]) if rows else ()
    if header not in (FINDING_COLUMNS, FINDING_COLUMNS_V1):  # a file written before start_s
        raise ReportError(f"{path}: header is {list(header)}, expected {list(FINDING_COLUMNS)}")
    body = rows[1:]
    for n, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise ReportError(f"{path}: record {n} has {len(row)} fields, expected {len(header)}")
    raw = pd.DataFrame(body, columns=list(header), dtype=object)
    for col in FINDING_COLUMNS[len(header) :]:
        raw[col] = ""  # the appended columns of an older file: no value
    return _typed(raw, path)


def _typed(raw: pd.DataFrame, path: Path) -> pd.DataFrame:
    bad = sorted(set(raw["severity"]) - set(SEVERITY_DTYPE.categories))
    if bad:
        raise ReportError(
            f"{path}: unknown severity {bad}; known: {list(SEVERITY_DTYPE.categories)}"
        )
    out = pd.DataFrame(index=pd.RangeIndex(len(raw)))
    try:
        for col in FINDING_COLUMNS:
            if col in _INT_COLUMNS:
                out[col] = pd.array([int(v) for v in raw[col]], dtype="int64")
            elif col == "confidence":
                out[col] = pd.array([float(v) for v in raw[col]], dtype="float64")
            elif col in _OPTIONAL_FLOATS:
                values = [float(v) if v != "" else math.nan for v in raw[col]]
                out[col] = pd.array(values, dtype="float64")
            elif col == "severity":
                out[col] = pd.Categorical(list(raw[col]), dtype=SEVERITY_DTYPE)
            elif col == "chain":
                out[col] = pd.Series(
                    [tuple(v.split(CHAIN_SEP)) if v else () for v in raw[col]], dtype=object
                )
            elif col == "evidence":
                out[col] = pd.Series(
                    [_parse_evidence(v, f"{path} record {i + 2}") for i, v in enumerate(raw[col])],
                    dtype=object,
                )
            else:
                out[col] = pd.array(list(raw[col]), dtype="string")
    except (ValueError, OverflowError) as err:  # OverflowError: an int beyond int64
        raise ReportError(f"{path}: column {col!r}: {err}") from err
    return out


def load(folder: str | Path) -> pd.DataFrame:
    """findings.csv of a bag folder (or of every bag folder under a parent), with dtypes.

    ints int64, confidence float64, text "string", severity an ordered category
    (info < warning < error), evidence a dict, chain a tuple of sub-rule names; start_s,
    end_s, obstacle_x_m and obstacle_y_m float64 (NaN where empty, and for a file written
    before those columns were appended), light_id "string" ("" where none).
    """
    files = _findings_files(Path(folder))
    frames = [_read_one(p) for p in files]
    if len(frames) == 1:
        return frames[0]
    table = pd.concat(frames, ignore_index=True)
    # concat of categoricals with equal dtypes keeps the dtype; be explicit anyway
    table["severity"] = table["severity"].astype(SEVERITY_DTYPE)
    return table


def to_findings(table: pd.DataFrame) -> list[Finding]:
    """The rows of a `load()` table as Finding objects again."""
    out: list[Finding] = []
    for rec in table.to_dict("records"):
        out.append(
            Finding(
                bag=str(rec["bag"]),
                rule_id=str(rec["rule_id"]),
                source=str(rec["source"]),
                first_frame=int(rec["first_frame"]),
                last_frame=int(rec["last_frame"]),
                start_ns=int(rec["start_ns"]),
                end_ns=int(rec["end_ns"]),
                claimed=str(rec["claimed"]),
                inferred=str(rec["inferred"]),
                confidence=float(rec["confidence"]),
                explanation=str(rec["explanation"]),
                severity=Severity(str(rec["severity"])),
                chain=tuple(rec["chain"]),
                evidence=dict(rec["evidence"]),
                start_s=_nan_none(rec["start_s"]),
                end_s=_nan_none(rec["end_s"]),
                light_id=str(rec["light_id"]),
                obstacle_x_m=_nan_none(rec["obstacle_x_m"]),
                obstacle_y_m=_nan_none(rec["obstacle_y_m"]),
            )
        )
    return out


def _nan_none(value: object) -> float | None:
    """An optional float column's value: None where it was empty (NaN)."""
    number = float(value)  # type: ignore[arg-type]
    return None if math.isnan(number) else number
