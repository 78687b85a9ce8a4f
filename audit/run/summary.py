"""`summary.json` of one log: counts per rule and source, inputs, coverage of each role,
warnings, timings, reasoning statistics and versions."""

from __future__ import annotations

import dataclasses
import platform
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from audit import __version__
from audit.config import AuditConfig
from audit.ingest.tables import (
    LIGHT_CLAIM_ROLES,
    OBJECT_CLAIM_ROLES,
    LogTables,
    Role,
)
from datalog.findings import Finding
from datalog.vocab import Severity
from reports.model import summary_counts

_SEVERITY_RANK = {Severity.INFO: 0, Severity.WARNING: 1, Severity.ERROR: 2}


def count_at_or_above(findings: Sequence[Finding], severity: str) -> int:
    floor = _SEVERITY_RANK[Severity(severity)]
    return sum(1 for f in findings if _SEVERITY_RANK[f.severity] >= floor)


def _coverage(tables: LogTables) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for role in Role:
        cov = tables.coverage.get(role)
        if cov is None:
            continue
        out[role.value] = {
            "kind": _role_kind(role),
            "topic": cov.topic,
            "present": cov.present,
            "usable": cov.usable,
            "messages": cov.messages,
            "failed": cov.failed,
            "matched_frames": cov.matched_frames,
            "unmatched": cov.unmatched,
            "error": cov.error,
            "slow_path": cov.slow_path,  # hot-topic messages rosbags decoded one by one
        }
    # the front camera is one role in two forms: either serves it
    pair = (Role.CAMERA.value, Role.CAMERA_COMPRESSED.value)
    for mine, other in (pair, pair[::-1]):
        if mine in out and other in out and not out[mine]["usable"] and out[other]["usable"]:
            out[mine]["served_by"] = other
    return out


def _role_kind(role: Role) -> str:
    if role in (Role.TRUTH_LIGHT, Role.TRUTH_OBJECTS, Role.LIGHT_STATUS):
        return "ground_truth"
    if role in (*LIGHT_CLAIM_ROLES, *OBJECT_CLAIM_ROLES):
        return "claim"
    return "evidence"


def bag_summary(
    path: Path,
    tables: LogTables,
    cfg: AuditConfig,
    findings: Sequence[Finding],
    laps: Mapping[str, float],
    n_reasoned: int,
    derivations: Any,
    reasoned_frames: np.ndarray | None = None,
) -> dict[str, Any]:
    """`reasoned_frames`: the frames the reasoning ran on (None: every frame)."""
    stats = derivations.stats
    sources = sorted([*tables.light_claims, *tables.object_claims])
    warnings = list(tables.warnings)
    if not sources:
        warnings.append(_nothing_to_audit(tables))
    claimed = claimed_frames(tables)
    n_claimed_reasoned = (
        len(claimed) if reasoned_frames is None else int(np.isin(claimed, reasoned_frames).sum())
    )
    too_few = _too_few_reasoned(tables, cfg, len(claimed), n_claimed_reasoned)
    if too_few:
        warnings.append(too_few)
    summary: dict[str, Any] = dict(summary_counts(findings))
    summary.update(
        {
            "bag": tables.bag,
            "per_rule": dict(Counter(f.rule_id for f in findings)),
            "per_source": dict(Counter(f.source for f in findings)),
            "findings_at_or_above_threshold": count_at_or_above(findings, cfg.report.min_severity),
            "inputs": {
                "path": str(path),
                "rule_packs": list(cfg.rules),
                "claim_sources": sources,
                "invoke": cfg.invoke.mode,
                "perception": cfg.perception.enabled,
            },
            "frames_total": tables.n_frames,
            "frames_reasoned": n_reasoned,
            # the frames where some claim stream makes a claim, and how many were reasoned on
            "frames_claimed": len(claimed),
            "frames_claimed_reasoned": n_claimed_reasoned,
            "coverage": _coverage(tables),
            "junctions_approximated": tables.junctions_approximated,
            "warnings": warnings,
            "run_time_s": round(sum(laps.values()), 3),
            "timings_s": dict(laps),
            "reasoning_stats": {k: v for k, v in dataclasses.asdict(stats).items() if _jsonable(v)},
            "versions": _versions(),
        }
    )
    if too_few:
        summary["too_few_reasoned"] = too_few  # report.md shows it at the top
    return summary


def claimed_frames(tables: LogTables) -> np.ndarray:
    """The frames (sorted, unique) where at least one claim stream of the log claims something."""
    streams = [*tables.light_claims.values(), *tables.object_claims.values()]
    parts = [df["frame"].to_numpy(np.int64) for df in streams if len(df)]
    return np.unique(np.concatenate(parts)) if parts else np.zeros(0, dtype=np.int64)


def _too_few_reasoned(tables: LogTables, cfg: AuditConfig, claimed: int, reasoned: int) -> str:
    """The warning for a log whose claims were mostly not reasoned on ("" where enough were):
    its few or zero findings say little about the claims, so it must not read as clean."""
    floor = cfg.report.min_reasoned_share
    if claimed == 0 or reasoned >= floor * claimed:
        return ""
    why = ""
    if cfg.invoke.mode == "uncertainty":
        why = (
            f"; [invoke] mode = 'uncertainty' reasons only where the model's "
            f"{cfg.invoke.uncertainty} uncertainty passes the {cfg.invoke.threshold} threshold "
            "(lower it, or use --invoke always, to audit more)"
        )
    return (
        f"{tables.path}: only {reasoned} of the {claimed} claimed frames were reasoned on "
        f"({reasoned / claimed:.0%}; [report] min_reasoned_share = {floor:g}){why}. Findings "
        "were not sought on the other frames: few or no findings do not mean the claims are right"
    )


def _nothing_to_audit(tables: LogTables) -> str:
    """The warning for a log with no claim stream: its zero findings mean nothing."""
    roles = (*LIGHT_CLAIM_ROLES, *OBJECT_CLAIM_ROLES)
    topics = ", ".join(tables.coverage[r].topic for r in roles if r in tables.coverage)
    return (
        f"{tables.path}: no claim stream to audit (none of {topics} is usable), so no rule "
        "could fire: audit the camera with --perception, or remap a claim topic with "
        "--topic ROLE=NAME"
    )


def _jsonable(v: object) -> bool:
    return isinstance(v, int | float | str | bool) or v is None


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"commonsense-audit": __version__, "python": platform.python_version()}
    for dist in ("pyDatalog", "rosbags", "pandas", "numpy", "scikit-learn", "torch"):
        try:
            out[dist] = md.version(dist)
        except md.PackageNotFoundError:
            out[dist] = "absent"
    return out
