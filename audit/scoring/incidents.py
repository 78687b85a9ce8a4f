"""Incident level: findings matched to the injected errors of a manifest, scored per rule
pack and source."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from audit.errors import EvaluationError
from audit.scoring.frames import ratio
from audit.scoring.manifest import KIND_PACK, ErrorKind, check_manifest
from datalog.findings import Finding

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


PackKinds = Mapping[str, Sequence[str]]  # rule pack -> the error kinds it is scored against


def _kind_packs(pack_kinds: PackKinds | None) -> dict[str, set[str]]:
    """Error kind -> the packs whose findings may match it (KIND_PACK without `pack_kinds`)."""
    if pack_kinds is None:
        return {str(k): {p} for k, p in KIND_PACK.items()}
    out: dict[str, set[str]] = {}
    for pack, kinds in pack_kinds.items():
        for kind in kinds:
            out.setdefault(str(kind), set()).add(pack)
    return out


def match_findings(
    findings: Sequence[Finding] | pd.DataFrame,
    manifest: pd.DataFrame,
    *,
    tolerance_frames: int = 0,
    pack_kinds: PackKinds | None = None,
) -> list[tuple[int, int]]:
    """(finding index, manifest row) pairs that match; see the module doc for the test.
    `pack_kinds`: which packs' findings may match which error kinds (default KIND_PACK)."""
    if tolerance_frames < 0:
        raise EvaluationError(f"tolerance_frames must be >= 0, got {tolerance_frames}")
    ft = findings_table(findings)
    man = check_manifest(manifest)
    kind_packs = _kind_packs(pack_kinds)
    pairs: list[tuple[int, int]] = []
    use_bag = "bag" in man.columns
    for j, err in man.iterrows():
        packs = sorted(kind_packs.get(str(ErrorKind(str(err["kind"]))), ()))
        ok = (
            ft["pack"].isin(packs)
            & (ft["source"].astype(str) == str(err["source"]))
            & (ft["first_frame"] - tolerance_frames <= int(err["last_frame"]))
            & (ft["last_frame"] + tolerance_frames >= int(err["first_frame"]))
        )
        if use_bag:
            ok &= ft["bag"].astype(str) == str(err["bag"])
        pairs += [(int(i), int(j)) for i in np.flatnonzero(ok.to_numpy())]
    return sorted(pairs)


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
        "precision": ratio(len(f_true), len(f_true) + fp),
        "recall": ratio(tp, len(ev_errors)),
        "recall_all": ratio(len(matched_errors), len(es)),
    }


def score_findings(
    findings: Sequence[Finding] | pd.DataFrame,
    manifest: pd.DataFrame,
    *,
    tolerance_frames: int = 0,
    packs: Sequence[str] = (),
    skip_sources: Sequence[str] = (),
    pack_kinds: PackKinds | None = None,
) -> pd.DataFrame:
    """Incident-level scores per rule pack and source (EVAL_COLUMNS), "(all)" rows per pack.

    `packs` always get their "(all)" row, zeros included (a clean log shows up as such).
    Findings on `skip_sources` are left out: streams the manifest says nothing about (an
    offline model's claims, scored per frame against ground truth instead), whose findings
    would otherwise all count as false alarms. With `pack_kinds` (the packs that ran, each
    with the error kinds of its `[pack] error_kinds`) only those packs get rows, and an error
    of a kind no pack of them audits is left out instead of counting as a miss.
    """
    ft = findings_table(findings)
    if skip_sources:
        ft = ft[~ft["source"].astype(str).isin(list(skip_sources))].reset_index(drop=True)
    if pack_kinds is not None:
        ft = ft[ft["pack"].isin(list(pack_kinds))].reset_index(drop=True)
        packs = [*packs, *pack_kinds]
    man = check_manifest(manifest)
    pairs = match_findings(ft, man, tolerance_frames=tolerance_frames, pack_kinds=pack_kinds)
    kind_packs = _kind_packs(pack_kinds)
    man_packs = [kind_packs.get(str(ErrorKind(str(k))), set()) for k in man["kind"]]
    keys = sorted(
        set(zip(ft["pack"], ft["source"].astype(str)))
        | {(p, str(src)) for ps, src in zip(man_packs, man["source"]) for p in ps}
    )
    rows: list[dict[str, object]] = []
    for pack in sorted({p for p, _ in keys} | set(packs)):
        for p, source in keys:
            if p != pack:
                continue
            f_idx = [i for i in range(len(ft)) if ft["pack"][i] == p and ft["source"][i] == source]
            e_idx = [j for j in range(len(man)) if p in man_packs[j] and man["source"][j] == source]
            rows.append(_score_group(p, source, f_idx, e_idx, man["evidence"], pairs))
        f_all = [i for i in range(len(ft)) if ft["pack"][i] == pack]
        e_all = [j for j in range(len(man)) if pack in man_packs[j]]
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
                "precision": ratio(true_findings, true_findings + sums["fp"]),
                "recall": ratio(sums["tp"], sums["errors_evidence"]),
                "recall_all": ratio(sums["detected"], sums["errors"]),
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
