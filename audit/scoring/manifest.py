"""The manifest of injected errors (written by `audit simulate`): its columns, kinds and
checks."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path

import numpy as np
import pandas as pd

from audit.errors import EvaluationError


class ErrorKind(StrEnum):
    TRAFFIC_LIGHT_FLIP = "traffic_light_flip"
    OBSTACLE_MISSING = "obstacle_missing"


# kind -> the rule pack whose findings may match it
KIND_PACK: dict[ErrorKind, str] = {
    ErrorKind.TRAFFIC_LIGHT_FLIP: "traffic_light",
    ErrorKind.OBSTACLE_MISSING: "obstacle",
}
MANIFEST_COLUMNS: tuple[str, ...] = (
    "kind",
    "source",
    "start_ns",
    "end_ns",
    "first_frame",
    "last_frame",
    "evidence",
)
_TRUE = {"true", "1", "yes", "t", "y"}
_FALSE = {"false", "0", "no", "f", "n"}


def _parse_bool(value: object, where: str) -> bool:
    if isinstance(value, bool | np.bool_):
        return bool(value)
    text = str(value).strip().lower()
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    raise EvaluationError(f"{where}: evidence must be true or false, got {value!r}")


def check_manifest(table: pd.DataFrame, where: str = "manifest") -> pd.DataFrame:
    """The manifest with checked columns and dtypes (kind/source string, ints, evidence bool)."""
    missing = [c for c in MANIFEST_COLUMNS if c not in table.columns]
    if missing:
        raise EvaluationError(f"{where}: missing columns {missing}; needs {list(MANIFEST_COLUMNS)}")
    out = table.copy()
    kinds = {k.value for k in ErrorKind}
    bad = sorted(set(map(str, out["kind"])) - kinds)
    if bad:
        raise EvaluationError(f"{where}: unknown kind {bad}; kinds are {sorted(kinds)}")
    out["kind"] = out["kind"].astype(str).astype("string")
    out["source"] = out["source"].astype(str).astype("string")
    for col in ("start_ns", "end_ns", "first_frame", "last_frame"):
        try:
            out[col] = pd.to_numeric(out[col], errors="raise").astype("int64")
        except (ValueError, TypeError) as err:
            raise EvaluationError(f"{where}: column {col!r} must hold integers ({err})") from err
    out["evidence"] = [
        _parse_bool(v, f"{where} row {i + 2}") for i, v in enumerate(out["evidence"])
    ]
    out["evidence"] = out["evidence"].astype(bool)
    if "bag" in out.columns:
        out["bag"] = out["bag"].astype(str).astype("string")
    for bad, what in (
        (out["last_frame"] < out["first_frame"], "last_frame < first_frame"),
        (out["first_frame"] < 0, "a negative first_frame"),
        (out["end_ns"] < out["start_ns"], "end_ns < start_ns"),
    ):
        bad_rows = out.index[bad].tolist()
        if bad_rows:
            raise EvaluationError(f"{where}: {what} in rows {bad_rows}")
    return out.reset_index(drop=True)


def read_manifest(path: str | Path) -> pd.DataFrame:
    p = Path(path)
    try:
        table = pd.read_csv(p, dtype=str, keep_default_na=False)
    except FileNotFoundError:
        raise EvaluationError(f"{p}: manifest not found") from None
    except (OSError, UnicodeDecodeError, pd.errors.ParserError) as err:
        raise EvaluationError(f"{p}: cannot read manifest ({err})") from err
    except pd.errors.EmptyDataError:
        raise EvaluationError(f"{p}: manifest is empty (no header)") from None
    return check_manifest(table, str(p))
