"""The eval loop of `audit eval`, over the scoring of `audit.scoring` (findings against the
simulator's manifest of injected errors, and frame metrics; how a finding matches an error and
what each column means is that package's doc).

`evaluate_logs` is the loop of `audit eval`: each log audited, scored and written.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from audit.config import INVOKE_MODES, AuditConfig
from audit.errors import ConfigError
from audit.run.claims import OFFLINE_LIGHT_SOURCE
from audit.run.pipeline import (
    AuditResult,
    audit_bag,
    audit_bag_modes,
    rule_packs,
    write_options,
)
from audit.run.runner import BagOutcome, ProgressSink, output_names
from audit.scoring.frames import (
    light_frame_rows,
    pooled_frame_rows,
    pooled_uncertainty_row,
    uncertainty_split,
)
from audit.scoring.incidents import score_incidents, total_rows
from audit.scoring.manifest import KIND_PACK, ErrorKind, read_manifest
from audit.scoring.write import write_eval, write_frame_eval
from reports import write_reports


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
    # the packs that run, by their names (not the paths given to --rules), each scored against
    # the error kinds it declares; kinds no running pack audits are not its misses
    pack_kinds = {p.name: _error_kinds(p) for p in rule_packs(cfg)}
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
            skip_sources=(OFFLINE_LIGHT_SOURCE,),
            pack_kinds=pack_kinds,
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


def _error_kinds(pack: Any) -> tuple[str, ...]:
    """A pack's `[pack] error_kinds`; a pack without them that is named like a built-in one
    (a copy of its files) is scored as that one (KIND_PACK)."""
    declared = tuple(pack.error_kinds)
    known = [str(k) for k in ErrorKind]
    for kind in declared:
        if kind not in known:
            raise ConfigError(
                f"rule pack {pack.name} ({pack.path}): [pack] error_kinds names {kind!r}; "
                f"known: {', '.join(known)}"
            )
    return declared or tuple(str(k) for k, p in KIND_PACK.items() if p == pack.name)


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
