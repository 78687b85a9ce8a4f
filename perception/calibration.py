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
KINDS = ("aleatoric", "epistemic", "distance")  # distance: perception.density, when present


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


def calibrated_threshold(config: ModelConfig, kind: str, quantile: float) -> float:
    """The `quantile` (0..1) of `kind` uncertainty on the model's validation frames."""
    if kind not in KINDS:
        raise ModelError(f"uncertainty {kind!r} is not one of {', '.join(KINDS)}")
    if not 0.0 <= quantile <= 1.0:
        raise ModelError(f"calibration quantile must lie in [0, 1], got {quantile}")
    table = config.metrics.get(CALIBRATION_KEY)
    if not isinstance(table, dict) or not isinstance(table.get(kind), list):
        raise ModelError(
            f"model {config.name}: its config has no uncertainty calibration; retrain it with "
            "`audit train` or use a dynamic or numeric threshold"
        )
    values = np.asarray(table[kind], dtype=np.float64)
    if values.ndim != 1 or len(values) < 2 or np.any(np.diff(values) < 0):
        raise ModelError(f"model {config.name}: malformed calibration for {kind}")
    grid = np.linspace(0.0, 1.0, len(values))
    return float(np.interp(quantile, grid, values))
