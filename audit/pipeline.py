"""The one pipeline that wires the stages: ingest, perception, signals, reasoning, reports.

`audit_bag` is pure and idempotent per bag (same log and config, same result; it writes
nothing), so a fleet runner (Ray, multiprocessing) can map it over bags; `run_audit` is the
sequential driver the CLI uses, and writes each bag's reports.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import platform
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pandas as pd

from audit import __version__
from audit.config import AuditConfig
from audit.errors import ConfigError, IngestError, RunInterrupted, RunStopped, one_line_errors
from audit.ingest import read_log
from audit.ingest.tables import (
    LIGHT_CLAIM_COLUMNS,
    LIGHT_CLAIM_ROLES,
    OBJECT_CLAIM_ROLES,
    LogTables,
    Role,
)
from audit.signals import build_clusters, build_events, build_facts
from audit.signals.tracks import frame_period_s
from datalog import build_findings, frame_verdicts, load_pack, reason
from datalog.errors import RuleError
from datalog.findings import Finding
from datalog.vocab import LightState, Severity
from reports import write_reports
from reports.errors import ReportError
from reports.model import BagReport, summary_counts
from reports.registry import WriteOptions

OFFLINE_LIGHT_SOURCE = "offline/traffic_light"
_SEVERITY_RANK = {Severity.INFO: 0, Severity.WARNING: 1, Severity.ERROR: 2}

Progress = Callable[[str], None]


@dataclass(frozen=True)
class LightEvalData:
    """Per frame of the bag (index = frame): what frame-level evaluation needs, nothing more.

    `truth` and `offline` hold a light state, or "none" where no light governs the ego (the
    truth) or the model made no claim; `uncertainty` is the model's, NaN where not governed.
    """

    truth: pd.Series | None
    offline: pd.Series | None
    uncertainty: np.ndarray | None
    threshold: float | None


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
        return _count_at_or_above(self.report.findings, severity)


def _count_at_or_above(findings: Sequence[Finding], severity: str) -> int:
    floor = _SEVERITY_RANK[Severity(severity)]
    return sum(1 for f in findings if _SEVERITY_RANK[f.severity] >= floor)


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
    packs = [_load_pack(name, cfg) for name in cfg.rules]
    clock.lap("rules_load")

    say("ingest")
    tables = read_log(path, cfg.topics, tolerance_ms=cfg.align.tolerance_ms)
    clock.lap("ingest")

    uncertainty: np.ndarray | None = None
    threshold: float | None = None
    if cfg.perception.enabled and _has_camera(tables):
        say("perception")
        tables, uncertainty, threshold = _add_offline_light_claims(tables, cfg)
        clock.lap("perception")
    elif cfg.perception.enabled:
        tables = _without_camera(tables, cfg)

    say("events and clusters")
    events = _events(tables, cfg)
    clusters = build_clusters(events, tables, cfg.clusters)
    clock.lap("clustering")
    if bag_name:
        tables = dataclasses.replace(tables, bag=bag_name)
    shared = _Shared(path, tables, packs, uncertainty, threshold, events, clusters)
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


def _reason_and_report(s: _Shared, cfg: AuditConfig, clock: _Clock, say: Progress) -> AuditResult:
    tables = s.tables
    frames = _frames_to_reason(tables, cfg, s.uncertainty, s.threshold)

    say("signals")
    facts = build_facts(tables, s.events, s.clusters, cfg, frames=frames)
    clock.lap("signals")

    say("reasoning")
    derivations = reason(facts, s.packs, frames_per_kb=cfg.frames_per_kb, workers=cfg.workers)
    clock.lap("reasoning")
    stamps = tables.stamps_ns
    gap = merge_gap_frames(cfg.report.merge_gap_s, frame_period_s(tables))
    findings = build_findings(tables.bag, derivations, stamps, facts, s.packs, gap_frames=gap)
    verdicts = frame_verdicts(derivations, facts, stamps)
    clock.lap("findings")

    scenes = _scenes(tables, findings, cfg, s.clusters, s.events) if cfg.report.birdseye else {}
    clock.lap("scenes")

    n_reasoned = tables.n_frames if frames is None else len(frames)
    summary = _summary(s.path, tables, cfg, findings, clock.laps, n_reasoned, derivations)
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
        summary=summary,
    )
    return AuditResult(
        path=s.path,
        report=report,
        timings_s=dict(clock.laps),
        frames_reasoned=n_reasoned,
        n_frames=tables.n_frames,
        light_eval=_light_eval_data(tables, s.uncertainty, s.threshold),
    )


def _per_frame_states(claims: pd.DataFrame | None, n: int) -> pd.Series | None:
    if claims is None:
        return None
    out = pd.Series(np.full(n, "none", dtype=object), index=np.arange(n), dtype="string")
    rows = claims[claims["has_light"]]
    out.iloc[rows["frame"].to_numpy(np.int64)] = rows["state"].astype(str).to_numpy()
    return out


def _light_eval_data(
    tables: LogTables, uncertainty: np.ndarray | None, threshold: float | None
) -> LightEvalData:
    n = tables.n_frames
    return LightEvalData(
        truth=_per_frame_states(tables.truth_light, n),
        offline=_per_frame_states(tables.light_claims.get(OFFLINE_LIGHT_SOURCE), n),
        uncertainty=uncertainty,
        threshold=threshold,
    )


def write_options(cfg: AuditConfig) -> WriteOptions:
    return WriteOptions(birdseye=cfg.report.birdseye, max_pictures=cfg.report.max_pictures)


def _load_pack(name: str, cfg: AuditConfig) -> Any:
    try:
        return load_pack(name, cfg.rule_params.get(name))
    except RuleError as err:
        raise ConfigError(str(err)) from err


def _has_camera(tables: LogTables) -> bool:
    return tables.camera is not None and len(tables.camera) > 0


def _without_camera(tables: LogTables, cfg: AuditConfig) -> LogTables:
    """A log without front-camera images loses the offline stream, not its audit: the other
    claim streams are audited, and with `--invoke uncertainty` every frame is reasoned on
    (there is no model uncertainty to gate on). The log's warnings say so."""
    gate = (
        "; with no model uncertainty to gate on, the reasoning ran on every frame"
        if cfg.invoke.mode == "uncertainty"
        else ""
    )
    warning = (
        f"{tables.path}: {OFFLINE_LIGHT_SOURCE}: no front-camera images (role camera or "
        f"camera_compressed), so the light model was not run{gate}"
    )
    return dataclasses.replace(tables, warnings=(*tables.warnings, warning))


def _add_offline_light_claims(
    tables: LogTables, cfg: AuditConfig
) -> tuple[LogTables, np.ndarray, float]:
    """Run the traffic-light model on the camera; add its claims as `offline/traffic_light`.

    Returns the tables, the per-frame uncertainty (NaN where no light governs) and the
    invocation threshold on it.
    """
    from perception import calibrated_threshold, load_light_model
    from perception.errors import ModelError

    assert tables.camera is not None  # audit_bag_modes runs the model only on a camera log
    try:
        model = load_light_model(cfg.perception.light_model, _weights_dir(cfg))
    except ModelError as err:
        raise ConfigError(_model_error(err, cfg)) from err
    key = cfg.invoke.uncertainty
    if key == "distance" and model.density is None:
        raise ConfigError(
            f"[invoke] uncertainty = 'distance': model {model.name} has no feature density "
            "beside its weights; retrain it with `audit train`"
        )
    n = tables.n_frames
    prob_red = np.full(n, np.nan)
    unc = np.full(n, np.nan)
    dist = np.full(n, np.nan)
    for frames, images in tables.camera.iter_batches(cfg.perception.batch):
        pred = model.predict(images)
        prob_red[frames] = pred.prob_red
        if key != "temporal":
            unc[frames] = getattr(pred, key)
        dist[frames] = pred.distance
    gov = tables.governing
    has_light = gov["light_id"].to_numpy() != 0
    if key == "temporal":  # over the log: how the answer moves around each frame
        from perception.calibration import temporal_spread

        unc = temporal_spread(prob_red, gov["light_id"].to_numpy())
    unc[~has_light] = np.nan  # the model's task is the governing light: no light, no question
    warning = _out_of_distribution(tables, model, dist[has_light])
    if warning:
        tables = dataclasses.replace(tables, warnings=(*tables.warnings, warning))
    seen = ~np.isnan(prob_red)
    rows = pd.DataFrame(
        {
            "frame": np.arange(n, dtype=np.int64),
            "stamp_ns": tables.stamps_ns,
            "has_light": has_light & seen,
            "light_id": np.where(has_light & seen, gov["light_id"].to_numpy(), 0),
            # the model's task is binary (red or not): "not red" is a claim that one may go
            "state": np.where(prob_red >= 0.5, LightState.RED.value, LightState.GREEN.value),
            "confidence": np.where(seen, np.maximum(prob_red, 1.0 - prob_red), 0.0),
        }
    )
    rows = rows[seen].astype(LIGHT_CLAIM_COLUMNS).reset_index(drop=True)
    claims = dict(tables.light_claims)
    claims[OFFLINE_LIGHT_SOURCE] = rows
    calibrated = None
    if cfg.invoke.threshold == "calibrated":
        try:
            quantile = cfg.invoke.calibrated_quantile
            calibrated = calibrated_threshold(model.config, key, quantile)
        except ModelError as err:
            raise ConfigError(f"[invoke] threshold = 'calibrated': {err}") from err
    threshold = uncertainty_threshold(unc, cfg, calibrated)
    return dataclasses.replace(tables, light_claims=claims), unc, threshold


OOD_QUANTILE = 0.99  # a frame is unlike the training data beyond this validation quantile
OOD_WARN_SHARE = 0.5  # warn when at least this share of the asked frames is


def _out_of_distribution(tables: LogTables, model: Any, distance: np.ndarray) -> str:
    """A warning when most frames the model was asked about lie outside its training data:
    there its claims and its own uncertainty both mean little (the shipped model at night)."""
    from perception import calibrated_threshold
    from perception.errors import ModelError

    valid = distance[np.isfinite(distance)]
    if not valid.size:
        return ""
    try:
        bar = calibrated_threshold(model.config, "distance", OOD_QUANTILE)
    except ModelError:
        return ""  # no calibrated distance: nothing to compare with
    share = float(np.mean(valid > bar))
    if share < OOD_WARN_SHARE:
        return ""
    return (
        f"{tables.path}: {OFFLINE_LIGHT_SOURCE}: {share:.0%} of the {valid.size} frames the "
        f"light model was asked about lie outside its training data (feature distance above "
        f"the {OOD_QUANTILE:.0%} quantile of its validation frames); its claims and its "
        "uncertainty are unreliable on this log"
    )


def _events(tables: LogTables, cfg: AuditConfig) -> pd.DataFrame:
    """Behaviour events from the trajectories (default) or from the behaviour model."""
    if cfg.perception.behaviour_source != "model":
        return build_events(tables, cfg.signals)
    from audit.signals.model_events import model_events
    from perception import load_behaviour_model
    from perception.errors import ModelError

    try:
        model = load_behaviour_model(cfg.perception.behaviour_model, _weights_dir(cfg))
    except ModelError as err:
        raise ConfigError(_model_error(err, cfg)) from err
    return model_events(tables, cfg, model)


def _weights_dir(cfg: AuditConfig) -> Path | None:
    return Path(cfg.perception.weights_dir) if cfg.perception.weights_dir else None


def _model_error(err: Exception, cfg: AuditConfig) -> str:
    if not cfg.perception.weights_dir:
        return str(err)
    return f"{err} (from [perception] weights_dir; write a model there with `audit train --out`)"


def uncertainty_threshold(
    uncertainty: np.ndarray, cfg: AuditConfig, calibrated: float | None = None
) -> float:
    """The static threshold, the model's calibrated one (read from its config by the caller),
    or a fraction of the mean uncertainty over the bag (the paper's dynamic threshold)."""
    if cfg.invoke.threshold == "static":
        return cfg.invoke.static_threshold
    if cfg.invoke.threshold == "calibrated":
        if calibrated is None:
            raise ConfigError("[invoke] threshold = 'calibrated' needs the model's calibration")
        return calibrated
    valid = uncertainty[~np.isnan(uncertainty)]
    return float(cfg.invoke.dynamic_fraction * valid.mean()) if valid.size else np.inf


def _claims_not_red(tables: LogTables) -> np.ndarray:
    """Per frame: the offline light model claims a light that is not red."""
    out = np.zeros(tables.n_frames, dtype=bool)
    rows = tables.light_claims.get(OFFLINE_LIGHT_SOURCE)
    if rows is not None:
        rows = rows[rows["has_light"] & (rows["state"] != LightState.RED.value)]
        out[rows["frame"].to_numpy(np.int64)] = True
    return out


def _frames_to_reason(
    tables: LogTables,
    cfg: AuditConfig,
    uncertainty: np.ndarray | None,
    threshold: float | None = None,
) -> np.ndarray | None:
    if cfg.invoke.mode == "always":
        return None
    if uncertainty is None and cfg.perception.enabled and not _has_camera(tables):
        return None  # no camera, no model, no uncertainty: every frame (`_without_camera`)
    if uncertainty is None:
        raise ConfigError(
            "[invoke] mode = 'uncertainty' needs model uncertainty: enable perception "
            "(--perception) or use --invoke always"
        )
    if threshold is None:
        threshold = uncertainty_threshold(uncertainty, cfg)
    with np.errstate(invalid="ignore"):
        hot = uncertainty > threshold
    if cfg.invoke.claims == "not_red":
        hot &= _claims_not_red(tables)
    # an uncertain frame invokes the reasoning around it too: the light is hard to read on
    # this approach, and the behaviour that tells its state spans seconds, not one frame
    k = round(cfg.invoke.spread_s / frame_period_s(tables))
    if k > 0 and hot.any():
        # "full", then centred: "same" returns the kernel's length when it outgrows the log
        kernel = np.ones(2 * k + 1, dtype=np.int64)
        counts = np.convolve(hot.astype(np.int64), kernel, "full")[k : k + len(hot)]
        hot = (counts > 0) & ~np.isnan(uncertainty)
    return np.flatnonzero(hot).astype(np.int64)


def _scenes(
    tables: LogTables,
    findings: Sequence[Finding],
    cfg: AuditConfig,
    clusters: pd.DataFrame,
    events: pd.DataFrame,
) -> dict[int, Any]:
    from audit.scenes import scene_at
    from audit.signals.obstacle_facts import region_corners, swerve_table, with_swerves
    from audit.signals.tracks import frame_period_s, frames_for

    if any(f.rule_id.startswith("obstacle.") for f in findings):
        # the region the obstacle pack searched: from the cluster's box to where traffic
        # returns into the lane it left
        hold = frames_for(cfg.signals.obstacle_hold_s, frame_period_s(tables))
        clusters = with_swerves(clusters, swerve_table(tables, events, clusters, cfg.signals, hold))
    by_id = {int(c["cluster_id"]): c for _, c in clusters.iterrows()}
    out = {}
    for i, f in enumerate(findings[: cfg.report.max_pictures]):
        region = None
        if f.rule_id.startswith("obstacle."):
            ids = f.evidence.get("cluster_ids")
            cluster_ids = ids if isinstance(ids, list | tuple) else []
            hits = [by_id[int(c)] for c in cluster_ids if int(c) in by_id]
            if hits:
                region = region_corners(hits[0], cfg.signals)
        out[i] = scene_at(tables, f, region=region)
    return out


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


def _summary(
    path: Path,
    tables: LogTables,
    cfg: AuditConfig,
    findings: Sequence[Finding],
    laps: Mapping[str, float],
    n_reasoned: int,
    derivations: Any,
) -> dict[str, Any]:
    stats = derivations.stats
    sources = sorted([*tables.light_claims, *tables.object_claims])
    warnings = list(tables.warnings)
    if not sources:
        warnings.append(_nothing_to_audit(tables))
    summary: dict[str, Any] = dict(summary_counts(findings))
    summary.update(
        {
            "bag": tables.bag,
            "per_rule": dict(Counter(f.rule_id for f in findings)),
            "per_source": dict(Counter(f.source for f in findings)),
            "findings_at_or_above_threshold": _count_at_or_above(findings, cfg.report.min_severity),
            "inputs": {
                "path": str(path),
                "rule_packs": list(cfg.rules),
                "claim_sources": sources,
                "invoke": cfg.invoke.mode,
                "perception": cfg.perception.enabled,
            },
            "frames_total": tables.n_frames,
            "frames_reasoned": n_reasoned,
            "coverage": _coverage(tables),
            "junctions_approximated": tables.junctions_approximated,
            "warnings": warnings,
            "run_time_s": round(sum(laps.values()), 3),
            "timings_s": dict(laps),
            "reasoning_stats": {k: v for k, v in dataclasses.asdict(stats).items() if _jsonable(v)},
            "versions": _versions(),
        }
    )
    return summary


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


@dataclass(frozen=True)
class BagOutcome:
    path: Path
    result: AuditResult | None
    error: str = ""
    written: tuple[Path, ...] = ()


def output_names(paths: Sequence[Path]) -> list[str]:
    """One output folder name per log: its name without extension, made unique within a run
    (`town.bag` and `town.mcap` become `town-bag` and `town-mcap`)."""
    stems = [p.stem if p.is_file() else p.name for p in paths]  # as ingest names a log
    names = []
    for path, stem in zip(paths, stems):
        name = stem
        if stems.count(stem) > 1:
            name = f"{stem}-{path.suffix.lstrip('.') or 'dir'}"
        base, i = name, 2
        while name in names:
            name, i = f"{base}-{i}", i + 1
        names.append(name)
    return names


class ProgressSink(Protocol):
    def start(self, path: Path) -> None: ...
    def __call__(self, stage: str) -> None: ...
    def finish(self, outcome: BagOutcome) -> None: ...  # each log as it ends, ok or failed


def run_audit(
    paths: Sequence[Path],
    cfg: AuditConfig,
    out: Path,
    progress: ProgressSink | None = None,
    *,
    jobs: int = 1,
) -> list[BagOutcome]:
    """Audit every log and write its reports; the outcomes come back in the order of `paths`.

    A log that cannot be read or reported costs that log (its outcome carries the one-line
    error). A config, rule-pack or model error is the same for every log: it stops the run as
    `RunStopped`, which carries the outcomes of the logs finished before it.

    `jobs` > 1 audits that many logs at once, each in its own process (`audit_and_write`, the
    unit a distributed runner would map over the logs); stages are not reported then, only
    each log's `start` and `finish` as it ends, and each log's reasoning runs in its own
    process (`workers` = 1).
    """
    names = output_names(paths)
    if jobs > 1 and len(paths) > 1:
        return _run_parallel(paths, names, cfg, out, progress, jobs)
    outcomes: list[BagOutcome] = []
    for path, name in zip(paths, names):
        if progress is not None:
            progress.start(path)
        try:
            outcome = audit_and_write(path, cfg, out, name, progress)
        except KeyboardInterrupt as err:
            raise RunInterrupted(list(outcomes)) from err
        except Exception as err:
            if not isinstance(err, one_line_errors()):
                raise
            raise RunStopped(str(err), list(outcomes)) from err
        outcomes.append(outcome)
        if progress is not None:
            try:  # a stop that lands while the log's line is printed: the log is done
                progress.finish(outcome)
            except KeyboardInterrupt as err:
                raise RunInterrupted(list(outcomes)) from err
    return outcomes


def audit_and_write(
    path: Path,
    cfg: AuditConfig,
    out: Path,
    name: str,
    progress: Progress | None = None,
    *,
    torch_threads: int | None = None,
) -> BagOutcome:
    """One log: audit it and write its report folder. An unreadable log or an unwritable
    report is its outcome's error; a config, rule-pack or model error is raised.
    `torch_threads` caps the model's CPU threads (a worker among several on one machine)."""
    if torch_threads is not None and cfg.perception.enabled:
        from perception import set_threads

        set_threads(torch_threads)
    try:
        result = audit_bag(path, cfg, progress, bag_name=name)
        written = write_reports(out, result.report, options=write_options(cfg))
    except (IngestError, ReportError) as err:
        return BagOutcome(path, None, error=str(err))
    return BagOutcome(path, result, written=tuple(written))


def _run_parallel(
    paths: Sequence[Path],
    names: Sequence[str],
    cfg: AuditConfig,
    out: Path,
    progress: ProgressSink | None,
    jobs: int,
) -> list[BagOutcome]:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

    from audit.run import interrupt

    one = dataclasses.replace(cfg, workers=1)  # the logs are the parallel unit now
    threads = max(1, (os.cpu_count() or 1) // jobs)  # the cores shared out, not oversubscribed
    done: dict[int, BagOutcome] = {}
    stop: BaseException | None = None
    # spawn, not fork: a fresh interpreter per worker shares no torch or pyDatalog state
    pool = ProcessPoolExecutor(
        jobs, mp_context=multiprocessing.get_context("spawn"), initializer=interrupt.install_worker
    )
    pending: dict[Future[BagOutcome | None], int] = {}

    def collect(future: Future[BagOutcome | None], i: int) -> None:
        outcome = future.result()
        if outcome is None:  # the worker was stopped before it finished this log
            return
        done[i] = outcome  # a log already running when the run stopped still counts
        if progress is not None:
            progress.start(paths[i])
            progress.finish(outcome)

    with interrupt.deferred(), _shut_down_after(pool):
        try:
            for i, (path, name) in enumerate(zip(paths, names)):
                pending[pool.submit(_worker_job, path, one, out, name, threads)] = i
            while pending:
                if interrupt.requested():
                    raise KeyboardInterrupt
                finished, _ = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
                for future in sorted(finished, key=lambda f: pending[f]):
                    i = pending.pop(future)
                    if future.cancelled():
                        continue
                    err = future.exception()
                    if err is not None:
                        if stop is None:  # the first stops the run: start no other log
                            stop = err
                            for rest in pending:
                                rest.cancel()
                        continue
                    collect(future, i)
        except KeyboardInterrupt as err:
            # stop now, not when the running logs end: each worker unwinds the log it is on
            # and says so; what came back whole is listed as done
            _wind_down(pool, list(pending))
            for future, i in sorted(pending.items(), key=lambda kv: kv[1]):
                if future.done() and not future.cancelled() and future.exception() is None:
                    collect(future, i)
            raise RunInterrupted([done[k] for k in sorted(done)]) from err
    if stop is not None:
        if not isinstance(stop, one_line_errors()):
            raise stop
        raise RunStopped(str(stop), [done[k] for k in sorted(done)]) from stop
    return [done[i] for i in range(len(paths))]


@contextlib.contextmanager
def _shut_down_after(pool: Any) -> Iterator[None]:
    """The pool is shut down however the run ends (a stopped run has cancelled its queue and
    ended its workers already; shutting down again is a no-op then)."""
    try:
        yield
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


POLL_S = 0.2  # how often the parallel run looks for a stop request (SIGINT, SIGTERM)
WIND_DOWN_S = 30.0  # how long stopped workers get to unwind before they are killed


def _worker_job(
    path: Path, cfg: AuditConfig, out: Path, name: str, threads: int
) -> BagOutcome | None:
    """`audit_and_write` in a --jobs worker; None when the run was stopped before the log was
    done (`audit.run.interrupt.run_stoppable`)."""
    from audit.run import interrupt

    return interrupt.run_stoppable(
        lambda: audit_and_write(path, cfg, out, name, torch_threads=threads)
    )


def _wind_down(pool: Any, running: Sequence[Any]) -> None:
    """Cancel the logs not started, tell each worker to stop (SIGTERM: it unwinds the log it
    is on, then answers every job with None) and wait for their answers; a pool that has not
    answered within WIND_DOWN_S is killed."""
    from concurrent.futures import wait

    workers = list((getattr(pool, "_processes", None) or {}).values())  # no public handle
    # cancelled here, not by shutdown's cancel_futures, which does it later in the pool's own
    # thread: a future cancelled that way never wakes `wait`
    started = [f for f in running if not f.cancel()]
    pool.shutdown(wait=False)
    for proc in workers:
        proc.terminate()
    if wait(started, timeout=WIND_DOWN_S).not_done:
        for proc in workers:
            proc.kill()
    for proc in workers:
        proc.join()
