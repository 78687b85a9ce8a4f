"""Scoring findings against the simulator's manifest of injected errors, and frame metrics.

Incident level (`score_findings`): a finding matches an injected error when the claim source
is equal, the error kind fits the finding's rule pack (traffic_light_flip <-> "traffic_light.",
obstacle_missing <-> "obstacle.") and the frame ranges overlap, widened by `tolerance_frames`
on each side (and, when the manifest has a `bag` column, the bag is equal). Per rule pack and
source (plus an "(all)" row per pack):

- ``errors`` / ``errors_evidence``: injected errors, and those marked evidence=true (the log
  holds the behaviour that lets commonsense see them);
- ``tp``: evidence errors matched by at least one finding; ``fn``: evidence errors matched by
  none; ``detected``: errors of either mark matched;
- ``findings``; ``fp``: findings matching no error at all; ``excused``: findings matching only
  evidence=false errors (a real error, just not one the rules are expected to see: not an FP);
- ``precision`` = matched findings / (matched findings + fp), over findings, so an incident
  split in two findings is not penalised; ``recall`` = tp / errors_evidence;
  ``recall_all`` = detected / errors. A ratio with a zero denominator is NaN.

Frame level (`score_frames`): accuracy, precision, recall and F1 of "red" against "not red"
for the paper's Tables 1 and 3 (baseline: the claim; hybrid: the corrected value).

`evaluate_logs` is the loop of `audit eval`: each log audited, scored and written.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any, TypeAlias

import numpy as np
import pandas as pd

from audit.atomic import write_text_atomic
from audit.config import INVOKE_MODES, AuditConfig
from audit.errors import ConfigError, EvaluationError
from audit.run.claims import OFFLINE_LIGHT_SOURCE
from audit.run.pipeline import AuditResult, audit_bag, audit_bag_modes, write_options
from audit.run.runner import BagOutcome, ProgressSink, output_names
from datalog.findings import Finding, FrameVerdict
from datalog.vocab import LightState
from reports import write_reports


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
EVAL_COLUMNS: tuple[str, ...] = (
    "pack",
    "source",
    "errors",
    "errors_evidence",
    "findings",
    "tp",
    "fp",
    "fn",
    "excused",
    "detected",
    "precision",
    "recall",
    "recall_all",
)
ALL_SOURCES = "(all)"
EVAL_CSV = "eval.csv"
EVAL_MD = "eval.md"
_TRUE = {"true", "1", "yes", "t", "y"}
_FALSE = {"false", "0", "no", "f", "n"}


# --- manifest -----------------------------------------------------------------------------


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


# --- incident matching --------------------------------------------------------------------


def findings_table(findings: Sequence[Finding] | pd.DataFrame) -> pd.DataFrame:
    """The columns matching needs (bag, rule_id, source, first_frame, last_frame)."""
    cols = ["bag", "rule_id", "source", "first_frame", "last_frame"]
    if isinstance(findings, pd.DataFrame):
        missing = [c for c in cols if c not in findings.columns]
        if missing:
            raise EvaluationError(f"findings table lacks columns {missing}")
        table = findings[cols].copy()
    else:
        table = pd.DataFrame(
            [(f.bag, f.rule_id, f.source, f.first_frame, f.last_frame) for f in findings],
            columns=cols,
        )
    table["pack"] = [str(r).split(".", 1)[0] for r in table["rule_id"]]
    return table.reset_index(drop=True)


def match_findings(
    findings: Sequence[Finding] | pd.DataFrame,
    manifest: pd.DataFrame,
    *,
    tolerance_frames: int = 0,
) -> list[tuple[int, int]]:
    """(finding index, manifest row) pairs that match; see the module doc for the test."""
    if tolerance_frames < 0:
        raise EvaluationError(f"tolerance_frames must be >= 0, got {tolerance_frames}")
    ft = findings_table(findings)
    man = check_manifest(manifest)
    pairs: list[tuple[int, int]] = []
    use_bag = "bag" in man.columns
    for j, err in man.iterrows():
        pack = KIND_PACK[ErrorKind(str(err["kind"]))]
        ok = (
            (ft["pack"] == pack)
            & (ft["source"].astype(str) == str(err["source"]))
            & (ft["first_frame"] - tolerance_frames <= int(err["last_frame"]))
            & (ft["last_frame"] + tolerance_frames >= int(err["first_frame"]))
        )
        if use_bag:
            ok &= ft["bag"].astype(str) == str(err["bag"])
        pairs += [(int(i), int(j)) for i in np.flatnonzero(ok.to_numpy())]
    return sorted(pairs)


def _ratio(num: int, den: int) -> float:
    return num / den if den else math.nan


def _score_group(
    pack: str,
    source: str,
    f_idx: list[int],
    e_idx: list[int],
    evidence: pd.Series,
    pairs: list[tuple[int, int]],
) -> dict[str, object]:
    fs, es = set(f_idx), set(e_idx)
    local = [(i, j) for i, j in pairs if i in fs and j in es]
    matched_errors = {j for _, j in local}
    f_true = {i for i, j in local if bool(evidence[j])}
    f_any = {i for i, _ in local}
    ev_errors = {j for j in es if bool(evidence[j])}
    tp = len(ev_errors & matched_errors)
    fp = len(fs - f_any)
    return {
        "pack": pack,
        "source": source,
        "errors": len(es),
        "errors_evidence": len(ev_errors),
        "findings": len(fs),
        "tp": tp,
        "fp": fp,
        "fn": len(ev_errors) - tp,
        "excused": len(f_any - f_true),
        "detected": len(matched_errors),
        "precision": _ratio(len(f_true), len(f_true) + fp),
        "recall": _ratio(tp, len(ev_errors)),
        "recall_all": _ratio(len(matched_errors), len(es)),
    }


def score_findings(
    findings: Sequence[Finding] | pd.DataFrame,
    manifest: pd.DataFrame,
    *,
    tolerance_frames: int = 0,
    packs: Sequence[str] = (),
    skip_sources: Sequence[str] = (),
) -> pd.DataFrame:
    """Incident-level scores per rule pack and source (EVAL_COLUMNS), "(all)" rows per pack.

    `packs` always get their "(all)" row, zeros included (a clean log shows up as such).
    Findings on `skip_sources` are left out: streams the manifest says nothing about (an
    offline model's claims, scored per frame against ground truth instead), whose findings
    would otherwise all count as false alarms.
    """
    ft = findings_table(findings)
    if skip_sources:
        ft = ft[~ft["source"].astype(str).isin(list(skip_sources))].reset_index(drop=True)
    man = check_manifest(manifest)
    pairs = match_findings(ft, man, tolerance_frames=tolerance_frames)
    man_pack = [KIND_PACK[ErrorKind(str(k))] for k in man["kind"]]
    keys = sorted(
        set(zip(ft["pack"], ft["source"].astype(str)))
        | set(zip(man_pack, man["source"].astype(str)))
    )
    rows: list[dict[str, object]] = []
    for pack in sorted({p for p, _ in keys} | set(packs)):
        for p, source in keys:
            if p != pack:
                continue
            f_idx = [i for i in range(len(ft)) if ft["pack"][i] == p and ft["source"][i] == source]
            e_idx = [j for j in range(len(man)) if man_pack[j] == p and man["source"][j] == source]
            rows.append(_score_group(p, source, f_idx, e_idx, man["evidence"], pairs))
        f_all = [i for i in range(len(ft)) if ft["pack"][i] == pack]
        e_all = [j for j in range(len(man)) if man_pack[j] == pack]
        rows.append(_score_group(pack, ALL_SOURCES, f_all, e_all, man["evidence"], pairs))
    table = pd.DataFrame(rows, columns=list(EVAL_COLUMNS))
    return _eval_dtypes(table)


score_incidents = score_findings  # the name the `audit eval` command uses

TOTAL_BAG = "(total)"


def total_rows(table: pd.DataFrame) -> pd.DataFrame:
    """Per pack, the sums over bags of the "(all)"-source rows, with ratios recomputed."""
    per_pack = table[table["source"] == ALL_SOURCES]
    counts = ["errors", "errors_evidence", "findings", "tp", "fp", "fn", "excused", "detected"]
    rows: list[dict[str, object]] = []
    for pack, group in per_pack.groupby("pack", sort=True):
        sums = {c: int(group[c].sum()) for c in counts}
        true_findings = sums["findings"] - sums["fp"] - sums["excused"]
        rows.append(
            {
                "bag": TOTAL_BAG,
                "pack": pack,
                "source": ALL_SOURCES,
                **sums,
                "precision": _ratio(true_findings, true_findings + sums["fp"]),
                "recall": _ratio(sums["tp"], sums["errors_evidence"]),
                "recall_all": _ratio(sums["detected"], sums["errors"]),
            }
        )
    return _eval_dtypes(pd.DataFrame(rows, columns=["bag", *EVAL_COLUMNS]))


def _eval_dtypes(table: pd.DataFrame) -> pd.DataFrame:
    for col in ("pack", "source"):
        table[col] = table[col].astype("string")
    for col in ("errors", "errors_evidence", "findings", "tp", "fp", "fn", "excused", "detected"):
        table[col] = table[col].astype("int64")
    for col in ("precision", "recall", "recall_all"):
        table[col] = table[col].astype("float64")
    return table


# --- frame level --------------------------------------------------------------------------


@dataclass(frozen=True)
class FrameScores:
    """Red vs not-red over the frames scored."""

    frames: int
    tp: int
    fp: int
    tn: int
    fn: int

    @property
    def accuracy(self) -> float:
        return _ratio(self.tp + self.tn, self.frames)

    @property
    def precision(self) -> float:
        return _ratio(self.tp, self.tp + self.fp)

    @property
    def recall(self) -> float:
        return _ratio(self.tp, self.tp + self.fn)

    @property
    def f1(self) -> float:
        # 2tp / (2tp + fp + fn): a model that finds no red among red frames scores 0, not n/a
        den = 2 * self.tp + self.fp + self.fn
        return 2 * self.tp / den if den else math.nan

    def as_dict(self) -> dict[str, float | int]:
        return {
            "frames": self.frames,
            "tp": self.tp,
            "fp": self.fp,
            "tn": self.tn,
            "fn": self.fn,
            "accuracy": self.accuracy,
            "precision": self.precision,
            "recall": self.recall,
            "f1": self.f1,
        }


FrameValues: TypeAlias = pd.Series | Sequence[str] | np.ndarray


def score_frames(
    truth: FrameValues,
    predicted: FrameValues,
    *,
    positive: str = LightState.RED.value,
    frames: Iterable[int] | None = None,
) -> FrameScores:
    """Frame-level metrics of `positive` (default "red") against every other value.

    Two Series are aligned on their index (the frame) and scored on the frames both hold;
    sequences must have equal length. `frames` restricts the score to those frames (the ones
    where the reasoning applies, as in the paper); it needs Series inputs.
    """
    if isinstance(truth, pd.Series) and isinstance(predicted, pd.Series):
        both = pd.concat([truth.rename("t"), predicted.rename("p")], axis=1, join="inner")
        if frames is not None:
            both = both[both.index.isin(list(frames))]
        t = both["t"].astype(str).to_numpy()
        p = both["p"].astype(str).to_numpy()
    else:
        if frames is not None:
            raise EvaluationError("score_frames: `frames` needs truth and predicted as Series")
        t = np.asarray([str(v) for v in truth])
        p = np.asarray([str(v) for v in predicted])
        if len(t) != len(p):
            raise EvaluationError(f"score_frames: {len(t)} truth values, {len(p)} predictions")
    t_pos, p_pos = t == positive, p == positive
    return FrameScores(
        frames=len(t),
        tp=int(np.sum(t_pos & p_pos)),
        fp=int(np.sum(~t_pos & p_pos)),
        tn=int(np.sum(~t_pos & ~p_pos)),
        fn=int(np.sum(t_pos & ~p_pos)),
    )


def verdict_series(
    verdicts: Sequence[FrameVerdict], source: str, field: str = "corrected"
) -> pd.Series:
    """Per-frame values of one claim stream from frame verdicts: "claimed" is the baseline,
    "corrected" the hybrid (the logic wins where it disagrees)."""
    if field not in ("claimed", "inferred", "corrected"):
        raise EvaluationError(f"verdict_series: field {field!r} is not claimed/inferred/corrected")
    rows = {v.frame: str(getattr(v, field)) for v in verdicts if v.source == source}
    return pd.Series(rows, dtype="string", name=field).sort_index()


# --- output -------------------------------------------------------------------------------


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return "n/a" if math.isnan(value) else f"{value:.3f}"
    return str(value).replace("|", "\\|")


def eval_markdown(table: pd.DataFrame) -> str:
    lines = ["# Evaluation against the injected-error manifest", "", *_md_table(table)]
    lines += [
        "",
        "tp/fn count errors marked evidence=true; fp counts findings matching no error; "
        "excused findings match only evidence=false errors. recall is over evidence=true "
        "errors, recall_all over all errors; precision is over findings. Findings on "
        "offline/traffic_light (the offline model's claims, which carry no injected errors) "
        "are scored per frame in eval_frames.md, not here.",
        "",
    ]
    return "\n".join(lines)


def write_eval(out_dir: str | Path, table: pd.DataFrame) -> list[Path]:
    """eval.csv and eval.md in `out_dir`, each written to a temporary name and renamed."""
    out = Path(out_dir)
    paths = [out / EVAL_CSV, out / EVAL_MD]
    try:
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(paths[0], table.to_csv(index=False, lineterminator="\n"))
        write_text_atomic(paths[1], eval_markdown(table))
    except OSError as err:
        raise EvaluationError(f"{out}: cannot write the evaluation ({err})") from err
    return paths


# --- frame level: the paper's Tables 1 and 3 ----------------------------------------------

POOLED = "(all)"  # the bag name of the rows pooled over every log of an evaluation

LIGHT_FRAME_COLUMNS = (
    "bag",
    "invoke",
    "system",
    "frames",
    "tp",
    "fp",
    "tn",
    "fn",
    "accuracy",
    "precision",
    "recall",
    "f1",
    "frames_reasoned",
    "share_reasoned",
)


def light_frame_rows(
    bag: str,
    invoke: str,
    truth: pd.Series,
    offline: pd.Series,
    verdicts: Sequence[FrameVerdict],
    source: str,
    frames_reasoned: int,
) -> list[dict[str, object]]:
    """Red-light detection per frame for the baseline model, the logic alone and the hybrid.

    Baseline and hybrid are scored on every frame of the bag ("none": no light governs, which
    counts as not red); the logic only on the frames where it infers a state (the paper's
    "frames in which the logic applies"). The hybrid is the model's claim, corrected where the
    rules found it inconsistent.
    """
    hybrid = offline.copy()
    corrected = verdict_series(verdicts, source, "corrected")
    hybrid.loc[corrected.index] = corrected
    inferred = verdict_series(verdicts, source, "inferred")
    inferred = inferred[inferred != ""]
    n = len(truth)
    rows = []
    for system, predicted, frames in (
        ("baseline", offline, None),
        ("logic", inferred, list(inferred.index)),
        ("hybrid", hybrid, None),
    ):
        s = score_frames(truth, predicted, frames=frames)
        rows.append(
            {
                "bag": bag,
                "invoke": invoke,
                "system": system,
                "frames": s.frames,
                "tp": s.tp,
                "fp": s.fp,
                "tn": s.tn,
                "fn": s.fn,
                "accuracy": s.accuracy,
                "precision": s.precision,
                "recall": s.recall,
                "f1": s.f1,
                "frames_reasoned": frames_reasoned,
                "share_reasoned": frames_reasoned / n if n else math.nan,
            }
        )
    return rows


def pooled_frame_rows(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Rows named POOLED: per (invoke, system), the frames of every log scored as one set
    (counts summed, then the measures), and the share of all their frames reasoned on."""
    table = pd.DataFrame(list(rows))
    out: list[dict[str, Any]] = []
    if table.empty:
        return out
    totals = table[table["system"] == "baseline"].groupby("invoke", sort=False)["frames"].sum()
    for (invoke, system), g in table.groupby(["invoke", "system"], sort=False):
        s = FrameScores(*(int(g[k].sum()) for k in ("frames", "tp", "fp", "tn", "fn")))
        reasoned = int(g["frames_reasoned"].sum())
        n = int(totals.get(invoke, 0))
        out.append(
            {
                "bag": POOLED,
                "invoke": invoke,
                "system": system,
                **s.as_dict(),
                "frames_reasoned": reasoned,
                "share_reasoned": reasoned / n if n else math.nan,
            }
        )
    return out


def pooled_uncertainty_row(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The POOLED row of the uncertainty table: means weighted by each log's frame counts;
    the threshold only where every log had the same one."""
    table = pd.DataFrame(list(rows))

    def weighted(mean: str, count: str) -> float:
        w = table[count].to_numpy(dtype=np.float64)
        m = table[mean].to_numpy(dtype=np.float64)
        keep = w > 0
        return float(np.sum(m[keep] * w[keep]) / np.sum(w[keep])) if keep.any() else math.nan

    thresholds = set(table["threshold"].round(12))
    return {
        "bag": POOLED,
        "uncertainty": "/".join(dict.fromkeys(table["uncertainty"].astype(str))),
        "threshold": thresholds.pop() if len(thresholds) == 1 else math.nan,
        "mean_when_wrong": weighted("mean_when_wrong", "frames_wrong"),
        "mean_when_right": weighted("mean_when_right", "frames_right"),
        "frames_wrong": int(table["frames_wrong"].sum()),
        "frames_right": int(table["frames_right"].sum()),
    }


def uncertainty_split(
    truth: pd.Series, offline: pd.Series, uncertainty: np.ndarray
) -> tuple[float, float, int, int]:
    """Mean uncertainty on the frames the model gets wrong and right (governed frames only)."""
    u = np.asarray(uncertainty, dtype=np.float64)
    seen = ~np.isnan(u) & (offline.to_numpy(dtype=str) != "none")
    red_t = truth.to_numpy(dtype=str) == LightState.RED.value
    red_p = offline.to_numpy(dtype=str) == LightState.RED.value
    wrong = seen & (red_t != red_p)
    right = seen & (red_t == red_p)

    def mean(mask: np.ndarray) -> float:
        return float(u[mask].mean()) if mask.any() else math.nan

    return mean(wrong), mean(right), int(wrong.sum()), int(right.sum())


def _md_table(table: pd.DataFrame) -> list[str]:
    cols = list(table.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += [
        "| " + " | ".join(_fmt(rec[c]) for c in cols) + " |" for rec in table.to_dict("records")
    ]
    return lines


def f1_gain_retention(table: pd.DataFrame) -> pd.DataFrame:
    """Per bag: F1 gain of the hybrid over the baseline in both modes, and the share kept."""
    rows = []
    for bag, group in table.groupby("bag", sort=False):
        f1 = {(r["invoke"], r["system"]): r["f1"] for r in group.to_dict("records")}
        base = f1.get(("always", "baseline"), math.nan)
        always = f1.get(("always", "hybrid"), math.nan) - base
        unc = f1.get(("uncertainty", "hybrid"), math.nan) - base
        share = group[group["invoke"] == "uncertainty"]["share_reasoned"]
        rows.append(
            {
                "bag": bag,
                "f1_baseline": base,
                "gain_always": always,
                "gain_uncertainty": unc,
                "gain_kept": unc / always if always and not math.isnan(always) else math.nan,
                "share_reasoned_uncertainty": float(share.iloc[0]) if len(share) else math.nan,
            }
        )
    return pd.DataFrame(rows)


FRAME_EVAL_CSV = "eval_frames.csv"
FRAME_EVAL_MD = "eval_frames.md"


def write_frame_eval(
    out_dir: str | Path, table: pd.DataFrame, uncertainty: pd.DataFrame
) -> list[Path]:
    """eval_frames.csv (the per-system table) and eval_frames.md (all three tables)."""
    out = Path(out_dir)
    gains = f1_gain_retention(table)
    text = [
        "# Red-light detection per frame: baseline model, logic, hybrid",
        "",
        "Baseline and hybrid are scored on every frame (no governing light counts as not red);",
        "the logic only where it infers a state. `uncertainty`: the reasoning ran only on the",
        "frames whose model uncertainty passed the threshold (share_reasoned of all frames).",
        "",
        *_md_table(table),
        "",
        "## F1 gain of the hybrid over the baseline",
        "",
        *_md_table(gains),
        "",
        "## Model uncertainty on frames it gets wrong and right",
        "",
        *_md_table(uncertainty),
        "",
    ]
    paths = [out / FRAME_EVAL_CSV, out / FRAME_EVAL_MD]
    try:
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(paths[0], table.to_csv(index=False, lineterminator="\n"))
        write_text_atomic(paths[1], "\n".join(text))
    except OSError as err:
        raise EvaluationError(f"{out}: cannot write the evaluation ({err})") from err
    return paths


# --- the eval loop: `audit eval` over its logs


@dataclass(frozen=True)
class EvalTables:
    """What `evaluate_logs` scored and wrote: incidents per log, rule pack and source (with
    the total rows), and with perception the frame-level and uncertainty tables."""

    incidents: pd.DataFrame
    frames: pd.DataFrame | None = None
    uncertainty: pd.DataFrame | None = None


def evaluate_logs(
    logs: Sequence[Path],
    manifests: Sequence[Path],
    cfg: AuditConfig,
    out: Path,
    progress: ProgressSink | None = None,
    *,
    tolerance_frames: int = 5,
) -> EvalTables:
    """Audit each log (its report folder written under `out`), score its findings against
    its manifest, and write eval.csv / eval.md (and, with perception, the frame-level tables
    in both invocation modes, from one ingest and model run per log)."""
    tables = []
    frame_rows: list[dict[str, Any]] = []
    unc_rows: list[dict[str, Any]] = []
    read = [read_manifest(path) for path in manifests]
    for log, name, manifest in zip(logs, output_names(logs), read):
        if progress is not None:
            progress.start(log)
        if cfg.perception.enabled:  # both invocation modes from one ingest and model run
            modes = (cfg.invoke.mode, *(m for m in INVOKE_MODES if m != cfg.invoke.mode))
            runs = audit_bag_modes(log, cfg, modes, progress, bag_name=name)
            result, by_mode = runs[0], dict(zip(modes, runs, strict=True))
        else:
            result = audit_bag(log, cfg, progress, bag_name=name)
        write_reports(out, result.report, options=write_options(cfg))
        if progress is not None:
            progress.finish(BagOutcome(log, result))
        table = score_incidents(
            result.findings,
            manifest,
            tolerance_frames=tolerance_frames,
            packs=cfg.rules,
            skip_sources=(OFFLINE_LIGHT_SOURCE,),
        )
        table.insert(0, "bag", result.report.bag)
        tables.append(table)
        if cfg.perception.enabled:
            rows, unc = _frame_eval(log, cfg, result, by_mode)
            frame_rows += rows
            unc_rows.append(unc)
    full = pd.concat(tables, ignore_index=True)
    full = pd.concat([full, total_rows(full)], ignore_index=True)
    write_eval(out, full)
    if not cfg.perception.enabled:
        return EvalTables(full)
    if len(logs) > 1:  # and every log's frames scored as one set
        frame_rows += pooled_frame_rows(frame_rows)
        unc_rows.append(pooled_uncertainty_row(unc_rows))
    frames = pd.DataFrame(frame_rows)
    unc_table = pd.DataFrame(unc_rows)
    write_frame_eval(out, frames, unc_table)
    return EvalTables(full, frames, unc_table)


def _frame_eval(
    log: Path, cfg: AuditConfig, result: Any, by_mode: Mapping[str, AuditResult]
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Frame-level red-light scores in both invocation modes (the paper's Tables 1 and 3)."""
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
