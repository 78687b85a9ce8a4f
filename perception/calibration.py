"""Uncertainty calibration: where a model's uncertainty lies on data like its training data.

`audit train` runs a light model over its own validation frames (held out, governed by a
light, as the audit asks it) and stores the percentiles 0..100 of both uncertainties in the
model's JSON (`metrics["calibration"]`). A static threshold read from them means "less sure
than on q of the frames it was validated on": a fixed bar for every log, unlike the paper's
dynamic threshold, which is relative to each log's own mean and so moves with the weather.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from perception.config import ModelConfig
from perception.errors import ModelError
from perception.models import Prediction

CALIBRATION_KEY = "calibration"
# distance: perception.density, when present; temporal: `temporal_spread` over a log
KINDS = ("aleatoric", "epistemic", "distance", "temporal")
TEMPORAL_HALF_WINDOW = 2  # frames each side (0.2 s at the log contract's 10 Hz)


def temporal_spread(
    prob_red: np.ndarray, light_id: np.ndarray, half_window: int = TEMPORAL_HALF_WINDOW
) -> np.ndarray:
    """How much the model's red probability moves around each frame: its standard deviation
    over the frames within `half_window` of it that the same light governs (NaN where no
    light governs or the model gave no answer).

    A single picture can look sure and be wrong; a light whose answer flickers from frame to
    frame while the scene barely changes is one the model cannot read (camera noise), which
    the per-frame evidential uncertainty often misses. A light's change of state moves it too,
    for a moment, like the dark frames around it in a real log.
    """
    p = np.asarray(prob_red, dtype=np.float64)
    light = np.asarray(light_id)
    n = len(p)
    if light.shape != p.shape:
        raise ModelError(f"temporal spread: {len(light)} light ids for {n} probabilities")
    if half_window < 0:
        raise ModelError(f"temporal spread: half window must be >= 0, got {half_window}")
    width = 2 * half_window + 1
    pad_p = np.pad(p, half_window, constant_values=np.nan)
    pad_l = np.pad(light, half_window, constant_values=0)
    idx = np.arange(n)[:, None] + np.arange(width)[None, :]
    window = pad_p[idx]
    window[pad_l[idx] != light[:, None]] = np.nan
    out = np.full(n, np.nan)
    asked = (light != 0) & np.isfinite(p)
    if asked.any():
        w = window[asked]
        mean = np.nanmean(w, axis=1, keepdims=True)
        out[asked] = np.sqrt(np.nanmean((w - mean) ** 2, axis=1))
    return out


def uncertainty_calibration(pred: Prediction) -> dict[str, Any]:
    """{"frames": n, "aleatoric": [p0 .. p100], "epistemic": [...], "distance": [...]} of
    `pred`; "distance" only where the model has a feature density."""
    if not len(pred):
        raise ModelError("calibration needs at least one validation frame")
    grid = np.linspace(0.0, 100.0, 101)
    out: dict[str, Any] = {"frames": len(pred)}
    for kind in KINDS:
        values = np.asarray(getattr(pred, kind, np.full(len(pred), np.nan)), dtype=np.float64)
        if np.isfinite(values).all():
            out[kind] = [round(float(v), 6) for v in np.percentile(values, grid)]
    return out


def percentiles(values: np.ndarray) -> list[float]:
    """The percentiles 0..100 of the finite `values`, as stored in a model's calibration."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if not v.size:
        raise ModelError("calibration needs at least one finite value")
    return [round(float(x), 6) for x in np.percentile(v, np.linspace(0.0, 100.0, 101))]


def calibrated_threshold(config: ModelConfig, kind: str, quantile: float) -> float:
    """The `quantile` (0..1) of `kind` uncertainty on the model's validation frames."""
    if kind not in KINDS:
        raise ModelError(f"uncertainty {kind!r} is not one of {', '.join(KINDS)}")
    if not 0.0 <= quantile <= 1.0:
        raise ModelError(f"calibration quantile must lie in [0, 1], got {quantile}")
    table = config.metrics.get(CALIBRATION_KEY)
    if not isinstance(table, dict) or not isinstance(table.get(kind), list):
        raise ModelError(
            f"model {config.name}: its config has no uncertainty calibration for {kind}; "
            "retrain it with "
            "`audit train` or use a dynamic or numeric threshold"
        )
    values = np.asarray(table[kind], dtype=np.float64)
    if values.ndim != 1 or len(values) < 2 or np.any(np.diff(values) < 0):
        raise ModelError(f"model {config.name}: malformed calibration for {kind}")
    grid = np.linspace(0.0, 1.0, len(values))
    return float(np.interp(quantile, grid, values))
