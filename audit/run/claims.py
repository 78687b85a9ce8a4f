"""The claim streams a model makes (`offline/*` sources) and the gating on its uncertainty.

The traffic-light model run on the front camera adds `offline/traffic_light` beside the log's
own claim streams; with `[invoke] mode = "uncertainty"` the reasoning runs only on the frames
where its uncertainty passes the threshold (and around them). `LightEvalData` keeps what
`audit eval` scores frame by frame.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from audit.config import AuditConfig
from audit.errors import ConfigError
from audit.ingest.tables import LIGHT_CLAIM_COLUMNS, LogTables
from audit.signals.tracks import frame_period_s
from datalog.vocab import LightState

OFFLINE_LIGHT_SOURCE = "offline/traffic_light"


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


def _per_frame_states(claims: pd.DataFrame | None, n: int) -> pd.Series | None:
    if claims is None:
        return None
    out = pd.Series(np.full(n, "none", dtype=object), index=np.arange(n), dtype="string")
    rows = claims[claims["has_light"]]
    out.iloc[rows["frame"].to_numpy(np.int64)] = rows["state"].astype(str).to_numpy()
    return out


def light_eval_data(
    tables: LogTables, uncertainty: np.ndarray | None, threshold: float | None
) -> LightEvalData:
    n = tables.n_frames
    return LightEvalData(
        truth=_per_frame_states(tables.truth_light, n),
        offline=_per_frame_states(tables.light_claims.get(OFFLINE_LIGHT_SOURCE), n),
        uncertainty=uncertainty,
        threshold=threshold,
    )


def has_camera(tables: LogTables) -> bool:
    return tables.camera is not None and len(tables.camera) > 0


def without_camera(tables: LogTables, cfg: AuditConfig) -> LogTables:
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


def add_offline_light_claims(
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
        model = load_light_model(cfg.perception.light_model, weights_dir(cfg))
    except ModelError as err:
        raise ConfigError(model_error(err, cfg)) from err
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


def weights_dir(cfg: AuditConfig) -> Path | None:
    return Path(cfg.perception.weights_dir) if cfg.perception.weights_dir else None


def model_error(err: Exception, cfg: AuditConfig) -> str:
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


def frames_to_reason(
    tables: LogTables,
    cfg: AuditConfig,
    uncertainty: np.ndarray | None,
    threshold: float | None = None,
) -> np.ndarray | None:
    if cfg.invoke.mode == "always":
        return None
    if uncertainty is None and cfg.perception.enabled and not has_camera(tables):
        return None  # no camera, no model, no uncertainty: every frame (`without_camera`)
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
