"""One log through the stages: ingest, perception, signals, reasoning, findings, scenes.

`audit_bag` is pure and idempotent per log (same log and config, same result; it writes
nothing), so a fleet runner (`audit.run.runner`, Ray) can map it over logs.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from audit.config import AuditConfig, pack_name
from audit.errors import ConfigError
from audit.ingest import read_log
from audit.ingest.tables import LogTables
from audit.run.claims import (
    LightEvalData,
    add_offline_light_claims,
    frames_to_reason,
    has_camera,
    light_eval_data,
    model_error,
    weights_dir,
    without_camera,
)
from audit.run.streams import claim_streams
from audit.run.summary import bag_summary, count_at_or_above
from audit.signals import build_clusters, build_events, build_facts
from audit.signals.tracks import frame_period_s
from datalog import build_findings, frame_verdicts, load_pack, reason
from datalog.errors import RuleError
from datalog.findings import Finding
from reports.model import BagReport
from reports.registry import WriteOptions

Progress = Callable[[str], None]


@dataclass(frozen=True)
class AuditResult:
    """What one bag's audit produced; `report` is what the writers turn into files."""

    path: Path
    report: BagReport
    timings_s: Mapping[str, float]
    frames_reasoned: int
    n_frames: int
    light_eval: LightEvalData | None = None  # for `audit eval`: truth and offline claims

    @property
    def findings(self) -> list[Finding]:
        return list(self.report.findings)

    def count_at_or_above(self, severity: str) -> int:
        return count_at_or_above(self.report.findings, severity)


@dataclass
class _Clock:
    laps: dict[str, float] = field(default_factory=dict)
    _t: float = field(default_factory=time.perf_counter)

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = round(self.laps.get(name, 0.0) + now - self._t, 4)
        self._t = now


def audit_bag(
    path: Path, cfg: AuditConfig, progress: Progress | None = None, bag_name: str | None = None
) -> AuditResult:
    """Audit one log. Raises AuditError subclasses (and RuleError) on input it cannot audit.

    `bag_name` names the output (default: the log's file name without extension).
    """
    return audit_bag_modes(path, cfg, (cfg.invoke.mode,), progress, bag_name)[0]


def audit_bag_modes(
    path: Path,
    cfg: AuditConfig,
    modes: Sequence[str],
    progress: Progress | None = None,
    bag_name: str | None = None,
) -> list[AuditResult]:
    """`audit_bag` once per invocation mode in `modes` ("always", "uncertainty"), sharing what
    does not depend on the mode: the log is read, the model run and the events clustered once.
    Each result is what `audit_bag` gives with `[invoke] mode` set to that mode."""
    say = progress or (lambda _msg: None)
    clock = _Clock()
    packs = rule_packs(cfg)
    clock.lap("rules_load")

    say("ingest")
    tables = read_log(path, cfg.topics, tolerance_ms=cfg.align.tolerance_ms)
    clock.lap("ingest")

    uncertainty: np.ndarray | None = None
    threshold: float | None = None
    if cfg.perception.enabled and has_camera(tables):
        say("perception")
        tables, uncertainty, threshold = add_offline_light_claims(tables, cfg)
        clock.lap("perception")
    elif cfg.perception.enabled:
        tables = without_camera(tables, cfg)
    bev_gate = None
    if cfg.perception.enabled and cfg.perception.bev_model:
        say("bird's-eye perception")
        tables, bev_gate = _offline_objects(tables, path, cfg)
        clock.lap("bev")

    say("events and clusters")
    events = _events(tables, cfg)
    clusters = build_clusters(events, tables, cfg.clusters)
    clock.lap("clustering")
    if bag_name:
        tables = dataclasses.replace(tables, bag=bag_name)
    shared = _Shared(path, tables, packs, uncertainty, threshold, events, clusters, bev_gate)
    results = []
    for mode in modes:
        mode_cfg = dataclasses.replace(cfg, invoke=dataclasses.replace(cfg.invoke, mode=mode))
        results.append(_reason_and_report(shared, mode_cfg, _Clock(dict(clock.laps)), say))
    return results


def merge_gap_frames(merge_gap_s: float, period_s: float) -> int:
    """`[report] merge_gap_s` as the number of silent frames a finding may bridge."""
    if merge_gap_s <= 0 or period_s <= 0:
        return 0
    return math.floor(merge_gap_s / period_s + 1e-6)


@dataclass(frozen=True)
class _Shared:
    """What every invocation mode of one log shares (`audit_bag_modes`)."""

    path: Path
    tables: LogTables
    packs: list[Any]
    uncertainty: np.ndarray | None
    threshold: float | None
    events: pd.DataFrame
    clusters: pd.DataFrame
    bev_gate: Any = None  # audit.bev.BevGate: the obstacle frames of --invoke uncertainty


def _offline_objects(tables: LogTables, path: Path, cfg: AuditConfig) -> tuple[LogTables, Any]:
    from audit.bev import add_offline_objects
    from perception.errors import ModelError

    try:
        tables, gate, _run = add_offline_objects(
            tables, path, cfg.perception.bev_model, weights_dir(cfg), min(cfg.perception.batch, 8)
        )
    except ModelError as err:
        raise ConfigError(model_error(err, cfg)) from err
    return tables, gate


def _reason_and_report(s: _Shared, cfg: AuditConfig, clock: _Clock, say: Progress) -> AuditResult:
    tables = s.tables
    frames = frames_to_reason(tables, cfg, s.uncertainty, s.threshold)
    if s.bev_gate is not None and cfg.invoke.mode == "uncertainty":
        # the obstacle reasoning's own frames: the epistemic uncertainty ahead passes the bird's-
        # eye model's static threshold (the light model's frames, if any, stay invoked too)
        hot = s.bev_gate.hot_frames()
        frames = hot if frames is None and not has_camera(tables) else frames
        frames = np.union1d(frames, hot).astype(np.int64) if frames is not None else None

    say("signals")
    facts = build_facts(tables, s.events, s.clusters, cfg.signals, frames=frames)
    clock.lap("signals")

    say("reasoning")
    derivations = reason(facts, s.packs, frames_per_kb=cfg.frames_per_kb, workers=cfg.workers)
    clock.lap("reasoning")
    stamps = tables.stamps_ns
    gap = merge_gap_frames(cfg.report.merge_gap_s, frame_period_s(tables))
    findings = build_findings(tables.bag, derivations, stamps, facts, s.packs, gap_frames=gap)
    verdicts = frame_verdicts(
        derivations,
        facts,
        stamps,
        claim_streams(tables),
        reasoned=None if frames is None else frames.tolist(),
        findings=findings,
    )
    clock.lap("findings")

    scenes, clips = (
        _scenes(tables, findings, cfg, s.clusters, s.events) if cfg.report.birdseye else ({}, {})
    )
    clock.lap("scenes")

    n_reasoned = tables.n_frames if frames is None else len(frames)
    summary = bag_summary(
        s.path, tables, cfg, findings, clock.laps, n_reasoned, derivations, reasoned_frames=frames
    )
    if frames is not None:
        threshold = s.threshold
        summary["invocation"] = {
            "uncertainty": cfg.invoke.uncertainty,
            "threshold": cfg.invoke.threshold,
            # None where no frame had an uncertainty (no light governs anywhere)
            "threshold_value": (
                float(threshold) if threshold is not None and np.isfinite(threshold) else None
            ),
            "spread_s": cfg.invoke.spread_s,
            "claims": cfg.invoke.claims,
        }
    report = BagReport(
        bag=tables.bag,
        path=str(s.path),
        findings=tuple(findings),
        verdicts=tuple(verdicts),
        scenes=scenes,
        clips=clips,
        summary=summary,
    )
    return AuditResult(
        path=s.path,
        report=report,
        timings_s=dict(clock.laps),
        frames_reasoned=n_reasoned,
        n_frames=tables.n_frames,
        light_eval=light_eval_data(tables, s.uncertainty, s.threshold),
    )


def write_options(cfg: AuditConfig) -> WriteOptions:
    return WriteOptions(
        birdseye=cfg.report.birdseye, max_pictures=cfg.report.max_pictures, clips=cfg.report.clips
    )


def rule_packs(cfg: AuditConfig) -> list[Any]:
    """The rule packs of `cfg.rules` (names or paths), loaded with their parameters."""
    return [_load_pack(name, cfg) for name in cfg.rules]


def _load_pack(name: str, cfg: AuditConfig) -> Any:
    try:
        # [rules.NAME] by the pack's name; the path given to --rules is still accepted
        params = cfg.rule_params.get(name, cfg.rule_params.get(pack_name(name)))
        return load_pack(name, params)
    except RuleError as err:
        raise ConfigError(str(err)) from err


def _events(tables: LogTables, cfg: AuditConfig) -> pd.DataFrame:
    """Behaviour events from the trajectories (default) or from the behaviour model."""
    if cfg.perception.behaviour_source != "model":
        return build_events(tables, cfg.signals)
    from audit.signals.model_events import model_events
    from perception import load_behaviour_model
    from perception.errors import ModelError

    try:
        model = load_behaviour_model(cfg.perception.behaviour_model, weights_dir(cfg))
    except ModelError as err:
        raise ConfigError(model_error(err, cfg)) from err
    return model_events(tables, cfg, model)


def _scenes(
    tables: LogTables,
    findings: Sequence[Finding],
    cfg: AuditConfig,
    clusters: pd.DataFrame,
    events: pd.DataFrame,
) -> tuple[dict[int, Any], dict[int, Any]]:
    """The picture's scene of each finding (up to the cap) and, with `[report] clips`, the
    scenes of its clip."""
    from audit.scenes import SceneBuilder
    from audit.signals.obstacle_facts import region_corners, swerve_table, with_swerves
    from audit.signals.tracks import frame_period_s, frames_for

    if any(f.rule_id.startswith("obstacle.") for f in findings):
        # the region the obstacle pack searched: from the cluster's box to where traffic
        # returns into the lane it left
        hold = frames_for(cfg.signals.obstacle_hold_s, frame_period_s(tables))
        clusters = with_swerves(clusters, swerve_table(tables, events, clusters, cfg.signals, hold))
    by_id = {int(c["cluster_id"]): c for _, c in clusters.iterrows()}
    builder = SceneBuilder(tables, clusters)
    out, clips = {}, {}
    for i, f in enumerate(findings[: cfg.report.max_pictures]):
        region = None
        if f.rule_id.startswith("obstacle."):
            ids = f.evidence.get("cluster_ids")
            cluster_ids = ids if isinstance(ids, list | tuple) else []
            hits = [by_id[int(c)] for c in cluster_ids if int(c) in by_id]
            if hits:
                region = region_corners(hits[0], cfg.signals)
        out[i] = builder.picture(f, region=region)
        if cfg.report.clips:
            clips[i] = builder.clip(f, out[i])
    return out, clips
