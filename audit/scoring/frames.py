"""Frame level: red against not red per frame (the paper's Tables 1 and 3), pooled over logs,
and the model's uncertainty on the frames it gets wrong and right."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np
import pandas as pd

from audit.errors import EvaluationError
from datalog.findings import FrameVerdict
from datalog.vocab import LightState


def ratio(num: int, den: int) -> float:
    """num / den; NaN where den is 0."""
    return num / den if den else math.nan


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
        return ratio(self.tp + self.tn, self.frames)

    @property
    def precision(self) -> float:
        return ratio(self.tp, self.tp + self.fp)

    @property
    def recall(self) -> float:
        return ratio(self.tp, self.tp + self.fn)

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
    "corrected" the hybrid (the logic's value wherever it infers one)."""
    if field not in ("claimed", "inferred", "corrected"):
        raise EvaluationError(f"verdict_series: field {field!r} is not claimed/inferred/corrected")
    rows = {v.frame: str(getattr(v, field)) for v in verdicts if v.source == source}
    return pd.Series(rows, dtype="string", name=field).sort_index()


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
    "frames in which the logic applies"). The hybrid is the model's claim where the logic
    infers nothing, the logic's value where it infers one (frames.csv's `corrected`).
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
