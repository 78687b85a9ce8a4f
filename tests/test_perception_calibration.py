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


def test_temporal_spread_is_the_std_over_the_same_light_within_the_window() -> None:
    from perception.calibration import temporal_spread

    p = np.array([0.1, 0.9, 0.1, 0.9, 0.1, 0.2, 0.2, 0.2, 0.8, np.nan])
    light = np.array([0, 7, 7, 7, 7, 7, 9, 9, 9, 9])
    got = temporal_spread(p, light, half_window=1)
    assert np.isnan(got[0])  # no light governs: no question asked
    assert got[1] == pytest.approx(np.std([0.9, 0.1]))  # frame 0 is no light's
    assert got[2] == pytest.approx(np.std([0.9, 0.1, 0.9]))
    assert got[5] == pytest.approx(np.std([0.1, 0.2]))  # frame 6 is another light's
    assert got[6] == pytest.approx(0.0)  # a steady answer does not move
    assert got[8] == pytest.approx(np.std([0.2, 0.8]))  # frame 9 gave no answer
    assert np.isnan(got[9])
    # a wider window sees more of the flicker; zero width sees none
    assert np.nanmax(temporal_spread(p, light, half_window=0)) == 0.0
    with pytest.raises(ModelError, match="light ids"):
        temporal_spread(p, light[:-1])
