"""Frame-level red-light metrics (the paper's Tables 1 and 3)."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from audit.evaluate import EvaluationError, score_frames, verdict_series
from datalog.findings import FrameVerdict


def test_counts_and_metrics_of_red_vs_not_red() -> None:
    truth = ["red", "red", "red", "green", "green", "yellow", "red", "off"]
    pred = ["red", "red", "green", "green", "red", "yellow", "yellow", "off"]
    s = score_frames(truth, pred)
    assert (s.tp, s.fp, s.tn, s.fn, s.frames) == (2, 1, 3, 2, 8)
    assert s.accuracy == pytest.approx(5 / 8)
    assert s.precision == pytest.approx(2 / 3)
    assert s.recall == pytest.approx(2 / 4)
    assert s.f1 == pytest.approx(2 * (2 / 3) * 0.5 / (2 / 3 + 0.5))
    assert s.as_dict()["f1"] == s.f1


def test_series_align_on_frames_and_restrict_to_frames() -> None:
    truth = pd.Series({0: "red", 1: "red", 2: "green", 3: "red"})
    pred = pd.Series({1: "red", 2: "red", 3: "green", 4: "red"})  # frame 0 and 4 unshared
    s = score_frames(truth, pred)
    assert (s.frames, s.tp, s.fp, s.fn) == (3, 1, 1, 1)
    only = score_frames(truth, pred, frames=[1, 3])
    assert (only.frames, only.tp, only.fn) == (2, 1, 1)


def test_no_red_at_all_gives_nan_not_a_crash() -> None:
    s = score_frames(["green", "off"], ["green", "off"])
    assert s.accuracy == 1.0
    assert math.isnan(s.precision) and math.isnan(s.recall) and math.isnan(s.f1)


def test_length_mismatch_is_an_error() -> None:
    with pytest.raises(EvaluationError, match="2 truth values, 1 predictions"):
        score_frames(["red", "red"], ["red"])


def test_verdicts_give_baseline_and_hybrid_series() -> None:
    verdicts = [
        FrameVerdict(0, 0, "/labels/traffic_light", "green", "red", "red"),
        FrameVerdict(1, 1, "/labels/traffic_light", "green", "", "green"),
        FrameVerdict(0, 0, "/perception/traffic_light", "red", "", "red"),
    ]
    truth = pd.Series({0: "red", 1: "green"})
    base = verdict_series(verdicts, "/labels/traffic_light", "claimed")
    hybrid = verdict_series(verdicts, "/labels/traffic_light")
    assert list(base) == ["green", "green"] and list(hybrid) == ["red", "green"]
    assert score_frames(truth, base).recall == 0.0
    assert score_frames(truth, hybrid).recall == 1.0
