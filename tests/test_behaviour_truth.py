"""Ground-truth behaviours from SUMO: derivation rules, the CSV beside the bag, scoring."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from audit.sim.truth import (
    LANE_CHANGE_HALF_FRAMES,
    TRUTH_COLUMNS,
    TruthEvent,
    behaviours_path,
    frame_labels,
    read_behaviours,
    score_frames,
    track_events,
)
from datalog.vocab import PAPER_BEHAVIOURS, Behaviour

B = Behaviour


def _obs(lanes: list[str], start: int = 0) -> list[tuple[int, str]]:
    return [(start + i, lane) for i, lane in enumerate(lanes)]


def test_lane_index_up_is_left_and_gets_a_nominal_span() -> None:
    lanes = ["e1_0"] * 20 + ["e1_1"] * 20 + ["e1_0"] * 20
    events = track_events(7, _obs(lanes), {})
    h = LANE_CHANGE_HALF_FRAMES
    assert [(e.behaviour, e.first_frame, e.last_frame) for e in events] == [
        (B.LANE_FOLLOW, 0, 19 - h),
        (B.CHANGE_LANE_LEFT, 20 - h, 19 + h),
        (B.LANE_FOLLOW, 20 + h, 39 - h),
        (B.CHANGE_LANE_RIGHT, 40 - h, 39 + h),
        (B.LANE_FOLLOW, 40 + h, 59),
    ]
    assert all(e.track_id == 7 for e in events)


def test_junction_direction_codes_and_span_clipped_to_the_edge() -> None:
    directions = {":J_0_0": "l", ":J_9_0": "l", ":K_1_0": "r", ":M_2_0": "s", ":N_0_0": "t"}
    lanes = (
        ["a_0"] * 2
        + ["a_1"] * 6  # lane change 2 frames after entering the edge: span clipped before
        + [":J_0_0"] * 3
        + [":J_9_0"] * 2  # second internal lane of the same left turn
        + ["b_0"] * 10
        + [":K_1_0"] * 4
        + ["c_0"] * 10
        + [":M_2_0"] * 3
        + ["d_0"] * 3
        + [":N_0_0"] * 2
        + [":X_0_0"]  # unknown link: lane_follow
    )
    got = [
        (e.behaviour, e.first_frame, e.last_frame) for e in track_events(1, _obs(lanes), directions)
    ]
    assert got == [
        (B.CHANGE_LANE_LEFT, 0, 6),
        (B.LANE_FOLLOW, 7, 7),
        (B.TURN_LEFT, 8, 12),
        (B.LANE_FOLLOW, 13, 22),
        (B.TURN_RIGHT, 23, 26),
        (B.LANE_FOLLOW, 27, 36),
        (B.STRAIGHT, 37, 39),
        (B.LANE_FOLLOW, 40, 42),
        (B.TURN_LEFT, 43, 44),
        (B.LANE_FOLLOW, 45, 45),
    ]


def test_a_gap_in_range_starts_a_new_event_and_no_change_across_it() -> None:
    obs = _obs(["e_0"] * 5) + _obs(["e_1"] * 5, start=9)
    events = track_events(3, obs, {})
    assert [(e.behaviour, e.first_frame, e.last_frame) for e in events] == [
        (B.LANE_FOLLOW, 0, 4),
        (B.LANE_FOLLOW, 9, 13),
    ]


def _events(rows: list[tuple[int, str, int, int]]) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=list(TRUTH_COLUMNS))


def test_scores_perfect_uncovered_and_stop_as_lane_follow() -> None:
    truth = _events([(-1, "lane_follow", 0, 9), (-1, "turn_left", 10, 19), (5, "straight", 0, 9)])
    perfect = score_frames(truth, truth)
    assert perfect.macro_f1 == 1.0 and perfect.accuracy == 1.0 and perfect.samples == 30
    pred = _events([(-1, "stop", 0, 9), (-1, "turn_right", 10, 14), (-1, "turn_left", 15, 19)])
    s = score_frames(truth, pred)
    assert s.covered == 20  # track 5 is not predicted at all: its samples count as wrong
    assert s.f1["lane_follow"] == 1.0
    assert s.f1["turn_left"] == pytest.approx(2 * 5 / (10 + 5))
    assert s.f1["turn_right"] == 0.0 and s.f1["straight"] == 0.0
    assert np.isnan(s.f1["change_lane_left"])
    assert s.macro_f1 == pytest.approx(np.mean([1.0, 2 * 5 / 15, 0.0, 0.0]))
    assert len(frame_labels(truth)) == 30


# ---- from a real SUMO run ----


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("libsumo")
    from audit.sim import SimConfig, simulate

    cfg = SimConfig(
        vehicles=60,
        duration_s=25.0,
        seed=404,
        warmup_s=5.0,
        camera=False,
        flip_rate_per_min=0.0,
        out=tmp_path_factory.mktemp("truth") / "t.bag",
    )
    paths = simulate(cfg)
    assert behaviours_path(paths[0]) in paths
    return paths[0]


def test_truth_file_fits_the_bag(bag: Path) -> None:
    from audit.ingest import read_log
    from audit.ingest.tables import DEFAULT_TOPICS

    tables = read_log(bag, DEFAULT_TOPICS)
    truth = read_behaviours(behaviours_path(bag))
    assert list(truth.columns) == list(TRUTH_COLUMNS)
    assert set(truth["behaviour"]) <= {b.value for b in PAPER_BEHAVIOURS}
    assert (truth["first_frame"] <= truth["last_frame"]).all()
    assert truth["first_frame"].min() >= 0 and truth["last_frame"].max() < tables.n_frames
    # the ego covers every frame exactly once
    ego = truth[truth["track_id"] == -1]
    assert (ego["last_frame"] - ego["first_frame"] + 1).sum() == tables.n_frames
    present = set(zip(tables.objects["track_id"], tables.objects["frame"]))
    for row in truth[truth["track_id"] != -1].itertuples():
        assert (row.track_id, row.first_frame) in present
        assert (row.track_id, row.last_frame) in present
    for _, events in truth.groupby("track_id"):
        events = events.sort_values("first_frame")
        assert (events["first_frame"].to_numpy()[1:] > events["last_frame"].to_numpy()[:-1]).all()
    assert truth["track_id"].nunique() > 5


def test_junction_truth_lies_in_junction_polygons(bag: Path) -> None:
    from audit.ingest import read_log
    from audit.ingest.tables import DEFAULT_TOPICS
    from audit.signals.geometry import NO_JUNCTION, junction_of_points
    from audit.signals.tracks import ego_track

    tables = read_log(bag, DEFAULT_TOPICS)
    frames = frame_labels(read_behaviours(behaviours_path(bag)))
    turning = frames[frames["behaviour"].isin(["straight", "turn_left", "turn_right"])]
    assert len(turning) > 20  # the ego's route crosses signalised junctions
    poses = pd.concat([ego_track(tables), tables.objects], ignore_index=True)
    at = turning.merge(poses, on=["track_id", "frame"])
    assert len(at) == len(turning)
    # SUMO puts a vehicle on the internal lane when its front bumper crosses the stop line;
    # the bag's pose is the box centre, up to half a truck behind it
    x, y = at["x_m"].to_numpy(), at["y_m"].to_numpy()
    inside = junction_of_points(x, y, tables.junctions, margin_m=4.5)
    assert np.mean(inside != NO_JUNCTION) > 0.9


def test_same_seed_same_truth(bag: Path, tmp_path: Path) -> None:
    from audit.sim import SimConfig, simulate

    cfg = SimConfig(
        vehicles=60,
        duration_s=25.0,
        seed=404,
        warmup_s=5.0,
        camera=False,
        flip_rate_per_min=0.0,
        out=tmp_path / "again.bag",
    )
    again = simulate(cfg)[0]
    assert behaviours_path(again).read_bytes() == behaviours_path(bag).read_bytes()


def test_truth_event_is_frozen() -> None:
    e = TruthEvent(1, B.STRAIGHT, 0, 1)
    with pytest.raises(AttributeError):
        e.track_id = 2  # type: ignore[misc]
