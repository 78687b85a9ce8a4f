"""Frame-level red-light metrics (the paper's Tables 1 and 3)."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from audit.errors import EvaluationError
from audit.scoring.frames import score_frames, verdict_series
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


def test_pooled_rows_score_every_log_as_one_set() -> None:
    from audit.scoring.frames import (
        POOLED,
        f1_gain_retention,
        light_frame_rows,
        pooled_frame_rows,
        pooled_uncertainty_row,
    )

    def rows(bag: str, truth: list[str], offline: list[str], fixed: dict[int, str], n_hot: int):
        t, o = pd.Series(truth), pd.Series(offline)
        verdicts = [
            FrameVerdict(i, i, "offline/x", o[i], fixed.get(i, ""), fixed.get(i, o[i]))
            for i in range(len(t))
        ]
        out = []
        for mode, reasoned in (("always", len(t)), ("uncertainty", n_hot)):
            v = verdicts if mode == "always" else [x for x in verdicts if x.frame < n_hot]
            out += light_frame_rows(bag, mode, t, o, v, "offline/x", reasoned)
        return out

    a = rows("a", ["red", "red", "green", "none"], ["green", "red", "green", "none"], {0: "red"}, 1)
    b = rows("b", ["red"] * 3 + ["green"] * 3, ["green"] * 6, {0: "red", 2: "red"}, 2)
    pooled = {(r["invoke"], r["system"]): r for r in pooled_frame_rows(a + b)}
    base = pooled[("always", "baseline")]
    assert base["bag"] == POOLED and base["frames"] == 10
    assert (base["tp"], base["fp"], base["tn"], base["fn"]) == (1, 0, 5, 4)
    assert base["f1"] == pytest.approx(2 / 6)
    hyb = pooled[("uncertainty", "hybrid")]
    assert (hyb["tp"], hyb["fn"]) == (3, 2)  # a: frame 0; b: frame 0 (frame 2 not reasoned)
    assert hyb["share_reasoned"] == pytest.approx(3 / 10)
    assert pooled[("always", "hybrid")]["tp"] == 4
    gains = f1_gain_retention(pd.DataFrame(a + b + list(pooled.values()))).set_index("bag")
    assert gains.loc[POOLED, "gain_kept"] == pytest.approx((6 / 8 - 2 / 6) / (8 / 9 - 2 / 6))
    unc = pooled_uncertainty_row(
        [
            {"bag": "a", "uncertainty": "aleatoric", "threshold": -0.9, "mean_when_wrong": -0.5,
             "mean_when_right": -0.9, "frames_wrong": 1, "frames_right": 3},
            {"bag": "b", "uncertainty": "aleatoric", "threshold": -0.8, "mean_when_wrong": -0.7,
             "mean_when_right": math.nan, "frames_wrong": 3, "frames_right": 0},
        ]
    )  # fmt: skip
    assert unc["mean_when_wrong"] == pytest.approx((-0.5 - 2.1) / 4)
    assert unc["mean_when_right"] == pytest.approx(-0.9)
    assert math.isnan(unc["threshold"]) and unc["frames_wrong"] == 4
