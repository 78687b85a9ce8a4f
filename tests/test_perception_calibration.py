"""perception/calibration.py: percentiles of a model's validation uncertainty, and the
threshold read back from a model's config."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from perception import ModelError, calibrated_threshold, default_config, uncertainty_calibration
from perception.models import Prediction


def _pred(aleatoric: np.ndarray) -> Prediction:
    n = len(aleatoric)
    return Prediction(
        alpha=np.ones((n, 2), np.float32),
        prob=np.full((n, 2), 0.5, np.float32),
        aleatoric=aleatoric.astype(np.float32),
        epistemic=(-aleatoric - 0.4).astype(np.float32),
        label=np.zeros(n, np.int64),
        label_names=("not_red", "red"),
    )


def test_percentiles_and_threshold_round_trip() -> None:
    values = np.linspace(-1.0, -0.5, 201)
    calib = uncertainty_calibration(_pred(values))
    assert calib["frames"] == 201
    assert calib["aleatoric"][0] == pytest.approx(-1.0)
    assert calib["aleatoric"][50] == pytest.approx(-0.75)
    assert calib["aleatoric"][100] == pytest.approx(-0.5)
    cfg = dataclasses.replace(default_config("tl_evidential"), metrics={"calibration": calib})
    assert calibrated_threshold(cfg, "aleatoric", 0.95) == pytest.approx(-0.525, abs=1e-4)
    assert calibrated_threshold(cfg, "aleatoric", 0.955) == pytest.approx(-0.5225, abs=1e-4)
    assert calibrated_threshold(cfg, "epistemic", 0.5) == pytest.approx(0.35, abs=1e-4)


def test_a_model_without_calibration_is_refused_by_name() -> None:
    cfg = default_config("tl_evidential")
    with pytest.raises(ModelError, match=r"tl_evidential.*no uncertainty calibration"):
        calibrated_threshold(cfg, "aleatoric", 0.95)


@pytest.mark.parametrize(
    ("kind", "quantile", "needle"),
    [("entropy", 0.5, "not one of"), ("aleatoric", 1.5, r"\[0, 1\]")],
)
def test_bad_kind_or_quantile(kind: str, quantile: float, needle: str) -> None:
    calib = uncertainty_calibration(_pred(np.linspace(-1.0, -0.5, 11)))
    cfg = dataclasses.replace(default_config("tl_evidential"), metrics={"calibration": calib})
    with pytest.raises(ModelError, match=needle):
        calibrated_threshold(cfg, kind, quantile)


def test_no_frames_no_calibration() -> None:
    with pytest.raises(ModelError, match="at least one"):
        uncertainty_calibration(_pred(np.zeros(0)))
