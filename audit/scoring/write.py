"""eval.csv / eval.md and eval_frames.csv / eval_frames.md, each written whole or not at all."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from audit.atomic import write_text_atomic
from audit.errors import EvaluationError
from audit.scoring.frames import f1_gain_retention
from reports.escape import md_text

EVAL_CSV = "eval.csv"
EVAL_MD = "eval.md"


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return "n/a" if math.isnan(value) else f"{value:.3f}"
    if isinstance(value, int):
        return str(value)
    return md_text(value)  # a log's name is data: no cell break, link or HTML from it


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


def _md_table(table: pd.DataFrame) -> list[str]:
    cols = list(table.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += [
        "| " + " | ".join(_fmt(rec[c]) for c in cols) + " |" for rec in table.to_dict("records")
    ]
    return lines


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
