"""Obstacle signals on small synthetic track tables: lane changes under tracker noise, the swerve
signature (one lane left, nobody driving on in it) and the obstacle region."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from test_signals_builder import LANE_W_M, Scene, lane_change, objects_table, profile_x, track

from audit.config import AuditConfig, SignalConfig
from audit.signals import build_clusters, build_events, build_facts
from audit.signals.obstacle_facts import (
    SWERVE_COLUMNS,
    _first_gap,
    _road_heading,
    region_corners,
    swerve_table,
)
from datalog import load_pack, reason

N = 300
LABELS = "/labels/objects"
SEEDS = range(10)


def _jittered(t: pd.DataFrame, rng: np.random.Generator) -> pd.DataFrame:
    """A tracker's view of a track: 0.3 m position, 3 deg heading and 0.3 m/s speed noise,
    3 % of the detections dropped."""
    t = t.copy()
    n = len(t)
    t["x_m"] += rng.normal(0.0, 0.3, n)
    t["y_m"] += rng.normal(0.0, 0.3, n)
    t["yaw_rad"] += np.deg2rad(rng.normal(0.0, 3.0, n))
    t["speed_mps"] = (t["speed_mps"] + rng.normal(0.0, 0.3, n)).clip(lower=0.0)
    return t[rng.random(n) >= 0.03]


def _lane_changes(objects: list[pd.DataFrame]) -> pd.DataFrame:
    scene = Scene(profile_x(N, 0.0, 10.0), np.full(N, -20.0), objects=objects, junctions=False)
    events = build_events(scene.tables(), SignalConfig())
    return events[events["behaviour"].str.startswith("change_lane")]


@pytest.mark.parametrize("speed_mps", [5.0, 12.0, 25.0])
def test_a_jittered_straight_track_has_no_lane_change(speed_mps: float) -> None:
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        straight = _jittered(track(1, profile_x(N, 0.0, speed_mps), np.zeros(N)), rng)
        assert _lane_changes([straight]).empty, seed


def test_a_real_lane_change_under_the_same_noise_is_found_once() -> None:
    found_once = 0
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        x, y = lane_change(N, 0.0, 12.0, at_x_m=120.0)
        changes = _lane_changes([_jittered(track(2, x, y), rng)])
        assert set(changes["behaviour"]) <= {"change_lane_left"}, seed  # never the other way
        found_once += len(changes) == 1
    # the noise is heavy (a tenth of a lane per frame): a change may be missed, rarely
    assert found_once >= len(SEEDS) - 1


def test_a_one_frame_jump_of_a_lane_and_back_is_no_lane_change() -> None:
    y = np.zeros(N)
    y[150] = -LANE_W_M  # a tracker's (or a simulator's) blip
    assert _lane_changes([track(3, profile_x(N, 0.0, 12.0), y)]).empty


# --- the swerve signature --------------------------------------------------------------------


def _cars_changing(
    ids: list[int],
    at_x_m: float,
    y0_m: float,
    shift_m: float,
    back_at_x_m: float | None = None,
    speed_mps: float = 12.0,
) -> list[pd.DataFrame]:
    """Cars driving east, 4 s apart, changing lane at at_x_m (and back later)."""
    out = []
    for i, tid in enumerate(ids):
        t0 = 40 * i
        x, y = lane_change(N - t0, 0.0, speed_mps, at_x_m=at_x_m, y0_m=y0_m, shift_m=shift_m)
        if back_at_x_m is not None:
            _, back = lane_change(N - t0, 0.0, speed_mps, at_x_m=back_at_x_m, shift_m=-shift_m)
            y = y + back
        out.append(track(tid, x, y, first_frame=t0))
    return out


def _audit(scene: Scene) -> tuple[dict[str, list[tuple[int | str, ...]]], pd.DataFrame]:
    cfg = AuditConfig()
    tables = scene.tables()
    events = build_events(tables, cfg.signals)
    clusters = build_clusters(events, tables, cfg.clusters)
    facts = build_facts(tables, events, clusters, cfg.signals)
    return facts, swerve_table(tables, events, clusters, cfg.signals, 100)


def _keep_right_scene(through_traffic: bool) -> Scene:
    """Two cars move from the left lane (y = 3.2) to the right one mid-block, far from any
    obstacle; with through traffic, three more drive on in the left lane."""
    cars = _cars_changing([20, 21], at_x_m=100.0, y0_m=LANE_W_M, shift_m=-LANE_W_M)
    if through_traffic:
        for i, tid in enumerate((30, 31, 32)):
            t0 = 30 + 40 * i
            cars.append(
                track(tid, profile_x(N - t0, 0.0, 13.0), np.full(N - t0, LANE_W_M), first_frame=t0)
            )
    return Scene(
        profile_x(N, 60.0, 12.0),
        np.full(N, -LANE_W_M),
        objects=cars,
        junctions=False,
        governed=False,
        object_claims={LABELS: objects_table()},
    )


def test_cars_keeping_right_while_others_drive_on_in_the_left_lane_use_the_lane() -> None:
    facts, swerves = _audit(_keep_right_scene(through_traffic=True))
    assert list(swerves.columns) == list(SWERVE_COLUMNS)
    clusters = {int(r[1]) for r in facts["lane_change_cluster"]}
    assert len(clusters) == 1
    cid = clusters.pop()
    assert facts["swerve_same_lane"] == [(cid, 2)]
    used = {int(r[1]) for r in facts["swerve_lane_used"] if r[0] == cid}
    assert used and used <= {30, 31, 32}
    assert reason(facts, [load_pack("obstacle")]).violations() == []
    # the same two cars without anybody driving on behind them: the lane looks blocked
    alone, _ = _audit(_keep_right_scene(through_traffic=False))
    assert alone["swerve_same_lane"] and not alone["swerve_lane_used"]


def _blocked_lane_scene(at_x_m: float, back_at_x_m: float | None) -> tuple[Scene, pd.DataFrame]:
    """A standing barrier in the right lane at x = 350; three cars (16 m/s) leave that lane at
    at_x_m (and come back past the barrier at back_at_x_m); nobody drives on in it. The labels
    claim the barrier."""
    barrier = track(90, np.full(N, 350.0), np.zeros(N), classification=10, length_m=1.0)
    cars = _cars_changing(
        [20, 21, 22], at_x_m, y0_m=0.0, shift_m=LANE_W_M, back_at_x_m=back_at_x_m, speed_mps=16.0
    )
    ego_x, ego_y = profile_x(N, 0.0, 12.0), np.full(N, LANE_W_M)
    scene = Scene(
        ego_x,
        ego_y,
        objects=[barrier, *cars],
        junctions=False,
        governed=False,
        object_claims={LABELS: objects_table(barrier)},
    )
    return scene, barrier


@pytest.mark.parametrize("back_at_x_m", [370.0, None])
def test_cars_leaving_a_blocked_lane_far_before_it_search_up_to_the_obstacle(
    back_at_x_m: float | None,
) -> None:
    # the changes start 250 m before the barrier: a region of region_ahead_m past where they
    # start (150 m) would fall 100 m short of it
    scene, _ = _blocked_lane_scene(at_x_m=100.0, back_at_x_m=back_at_x_m)
    facts, swerves = _audit(scene)
    clusters = {int(r[1]) for r in facts["lane_change_cluster"] if r[2] == "change_lane_left"}
    assert len(clusters) == 1
    cid = clusters.pop()
    assert (cid, 3) in facts["swerve_same_lane"]
    assert not [r for r in facts["swerve_lane_used"] if r[0] == cid]
    claimed = {(r[1], r[2], r[3]) for r in facts["claimed_object_ahead"]}
    assert (LABELS, cid, 90) in claimed
    row = swerves[swerves["cluster_id"] == cid].iloc[0]
    if back_at_x_m is not None:
        # traffic returns past the barrier: the region ends there, the estimate lies between
        assert 350.0 <= row["reentry_m"] <= back_at_x_m + 40.0
        assert row["left_at_m"] < row["obstacle_x_m"] < row["reentry_m"]
    else:
        assert np.isnan(row["reentry_m"])
        assert row["region_hi_m"] >= 350.0
    # the region's corners (the report's picture) hold the barrier too
    corners = region_corners(row, SignalConfig())
    assert corners[:, 0].min() <= 350.0 <= corners[:, 0].max()
    assert corners[:, 1].min() <= 0.0 <= corners[:, 1].max()


def test_the_returns_past_the_obstacle_are_no_swerve_of_their_own() -> None:
    # three cars go round a barrier in the right lane and come back into it past the barrier:
    # there they leave the left lane together, but they have just gone round the barrier
    n = 400
    barrier = track(90, np.full(n, 220.0), np.zeros(n), classification=10, length_m=1.0)
    cars = []
    for i, tid in enumerate((20, 21, 22)):
        t0 = 20 * i
        x, y = lane_change(n - t0, 40.0, 14.0, at_x_m=100.0, shift_m=LANE_W_M)
        _, back = lane_change(n - t0, 40.0, 14.0, at_x_m=250.0, shift_m=-LANE_W_M)
        cars.append(track(tid, x, y + back, first_frame=t0))
    scene = Scene(
        profile_x(n, 60.0, 11.0),
        np.full(n, -LANE_W_M),
        objects=[barrier, *cars],
        junctions=False,
        governed=False,
        object_claims={LABELS: objects_table()},
    )
    _, swerves = _audit(scene)
    assert list(swerves["behaviour"]) == ["change_lane_left"]
    assert swerves["members"].tolist() == [3]


def _spread_swerve_scene(claimed: bool) -> Scene:
    """A standing barrier in the right lane at x = 300; three cars (12 m/s) leave that lane
    25 m apart (at 100, 125, 150: no two start within DBSCAN's 5 m) and come back past the
    barrier at 330; the ego follows in the left lane."""
    barrier = track(90, np.full(N, 300.0), np.zeros(N), classification=10, length_m=1.0)
    cars = []
    for i, (tid, at) in enumerate(zip((20, 21, 22), (100.0, 125.0, 150.0))):
        t0 = 30 * i
        x, y = lane_change(N - t0, 40.0, 12.0, at_x_m=at, shift_m=LANE_W_M)
        _, back = lane_change(N - t0, 40.0, 12.0, at_x_m=330.0, shift_m=-LANE_W_M)
        cars.append(track(tid, x, y + back, first_frame=t0))
    return Scene(
        profile_x(N, 60.0, 11.0),
        np.full(N, LANE_W_M),
        objects=[barrier, *cars],
        junctions=False,
        governed=False,
        object_claims={LABELS: objects_table(barrier) if claimed else objects_table()},
    )


def test_cars_leaving_one_lane_tens_of_metres_apart_are_one_swerve() -> None:
    facts, swerves = _audit(_spread_swerve_scene(claimed=False))
    assert swerves["members"].tolist() == [3]
    row = swerves.iloc[0]
    cid = int(row["cluster_id"])
    assert (cid, 3) in facts["swerve_same_lane"]
    assert (cid,) not in facts["swerve_open_ended"]
    assert not facts["swerve_lane_used"]
    # the barrier stands in the stretch nobody drove through
    assert row["left_at_m"] < 300.0 < row["reentry_m"]
    missed = reason(facts, [load_pack("obstacle")]).violations()
    assert missed and {v.support for v in missed} == {(("lane_change_cluster", cid),)}
    # the same scene with the barrier claimed: nothing missed
    claimed, _ = _audit(_spread_swerve_scene(claimed=True))
    assert reason(claimed, [load_pack("obstacle")]).violations() == []


def test_a_car_driving_on_in_the_vacated_lane_and_leaving_it_late_shows_it_open() -> None:
    # two cars keep right at x = 100; a third drives on in the left lane to x = 300 and only
    # then keeps right too: the left lane was open from the swerve to there
    cars = _cars_changing([20, 21], at_x_m=100.0, y0_m=LANE_W_M, shift_m=-LANE_W_M)
    x, y = lane_change(N - 20, 40.0, 13.0, at_x_m=300.0, y0_m=LANE_W_M, shift_m=-LANE_W_M)
    cars.append(track(30, x, y, first_frame=20))
    scene = Scene(
        profile_x(N, 60.0, 12.0),
        np.full(N, -LANE_W_M),
        objects=cars,
        junctions=False,
        governed=False,
        object_claims={LABELS: objects_table()},
    )
    facts, swerves = _audit(scene)
    assert swerves["members"].tolist() == [2]
    assert [r[1] for r in facts["swerve_lane_used"]] == [30]
    assert reason(facts, [load_pack("obstacle")]).violations() == []


def test_a_track_lost_while_driving_in_the_lane_opens_no_gap() -> None:
    # behind two cars that keep right, traffic drives on in the left lane, but the tracker
    # loses one car at x = 150 and first sees the next at x = 170: it drove on out of sight,
    # at least its stopping distance (13 m/s: 17 m at 5 m/s^2)
    cars = _cars_changing([20, 21], at_x_m=100.0, y0_m=LANE_W_M, shift_m=-LANE_W_M)
    lost = profile_x(N, 40.0, 13.0)
    cars.append(track(30, lost[lost <= 150.0], np.full(int((lost <= 150.0).sum()), LANE_W_M)))
    seen = profile_x(N - 40, 170.0, 13.0)
    cars.append(track(31, seen, np.full(N - 40, LANE_W_M), first_frame=40))
    scene = Scene(
        profile_x(N, 60.0, 12.0),
        np.full(N, -LANE_W_M),
        objects=cars,
        junctions=False,
        governed=False,
        object_claims={LABELS: objects_table()},
    )
    facts, _ = _audit(scene)
    assert facts["swerve_lane_used"]
    assert reason(facts, [load_pack("obstacle")]).violations() == []


def test_the_first_gap_skips_stretches_too_short_for_an_obstacle() -> None:
    spans = np.array([[0.0, 10.0], [11.0, 20.0], [30.0, 40.0]])
    assert _first_gap(spans, 5.0, 4.0) == (20.0, 30.0)
    left_at, reentry = _first_gap(spans, 5.0, 15.0)
    assert left_at == 40.0 and np.isnan(reentry)
    # a start nobody drove over is the gap's start
    assert _first_gap(spans, 25.0, 4.0) == (25.0, 30.0)


def test_the_swerve_frame_follows_the_road_not_the_members_noisy_headings() -> None:
    # the members' own headings carry a tracker's bias (3 deg: a lane's width in 60 m);
    # the traffic moving the same way nearby, lane changes among it, gives the road's
    members = pd.DataFrame(
        {"start_x_m": [100.0, 120.0], "start_y_m": [0.0, 0.0], "start_yaw_rad": [0.05, 0.06]}
    )
    rng = np.random.default_rng(0)
    along = np.linspace(0.0, 300.0, 400)
    yaw = rng.normal(0.0, np.deg2rad(3.0), 400)
    yaw[::10] = np.deg2rad(14.0)  # rows of lane changes, all to the left
    active = pd.DataFrame(
        {"x_m": along, "y_m": np.zeros(400), "yaw_rad": yaw, "moving": np.ones(400, dtype=bool)}
    )
    heading = _road_heading(members, active, SignalConfig())
    assert abs(heading) < np.deg2rad(0.5)


@pytest.mark.parametrize("crossing", [True, False], ids=["crossing-the-lanes", "from-the-lane"])
def test_cars_crossing_the_lanes_do_not_vacate_the_lane_between(crossing: bool) -> None:
    # two cars leave the middle lane to the right at x = 190 (seed 4002 of the robustness
    # matrix: keeping right). Crossing: they had come into it from the left lane 54 m before, so
    # they only passed through it; else they drove in it from the start and left it
    cars = []
    for i, tid in enumerate((20, 21)):
        t0 = 40 * i
        y0 = 2.0 * LANE_W_M if crossing else LANE_W_M
        x, y = lane_change(N - t0, 0.0, 12.0, at_x_m=100.0, y0_m=y0, shift_m=-LANE_W_M)
        if not crossing:
            y = np.full(N - t0, LANE_W_M)
        _, second = lane_change(N - t0, 0.0, 12.0, at_x_m=190.0, y0_m=0.0, shift_m=-LANE_W_M)
        cars.append(track(tid, x, y + second, first_frame=t0))
    scene = Scene(
        profile_x(N, 60.0, 12.0),
        np.full(N, 2.0 * LANE_W_M),
        objects=cars,
        junctions=False,
        governed=False,
        object_claims={LABELS: objects_table()},
    )
    facts, swerves = _audit(scene)
    middle = swerves[(swerves["band_lat_m"] - LANE_W_M).abs() < 1.0]
    assert len(middle) == 1
    cid = int(middle["cluster_id"].iloc[0])
    assert (cid, 0 if crossing else 2) in facts["swerve_same_lane"]
    if crossing:
        assert reason(facts, [load_pack("obstacle")]).violations() == []


@pytest.mark.parametrize("through_junction", [True, False], ids=["after-a-junction", "mid-block"])
def test_cars_choosing_their_lane_after_a_junction_vacate_nothing(through_junction: bool) -> None:
    # two cars drive east in the left lane (y = 3.2) and move right at x = 140, 30 m past the
    # junction (x 90-110) they have just come straight through; mid-block, the same drive
    # starts past the junction, and they have been in that lane as long as they were seen
    cars = []
    x0 = 40.0 if through_junction else 120.0
    for i, tid in enumerate((20, 21)):
        t0 = 40 * i
        x, y = lane_change(N - t0, x0, 12.0, 140.0 + 12.0 * i, y0_m=LANE_W_M, shift_m=-LANE_W_M)
        cars.append(track(tid, x, y, first_frame=t0))
    scene = Scene(
        profile_x(N, 20.0, 12.0),
        np.full(N, LANE_W_M),
        objects=cars,
        governed=False,
        object_claims={LABELS: objects_table()},
    )
    facts, swerves = _audit(scene)
    rights = swerves[swerves["behaviour"] == "change_lane_right"]
    assert len(rights) == 1
    cid = int(rights["cluster_id"].iloc[0])
    assert (cid, 0 if through_junction else 2) in facts["swerve_same_lane"]


@pytest.mark.parametrize("keep_side", ["right", "none"])
def test_leaving_a_lane_away_from_the_keep_side_always_vacates_it(keep_side: str) -> None:
    # car 20 keeps right into the right lane at x = 100, then leaves it to the left at x = 190,
    # 4.5 s later; car 21 drives in the right lane all along and leaves it at x = 200 (seed 505
    # of the held-out set: a stopped car ahead in the right lane). Moving away from the side
    # traffic keeps to needs a reason, however briefly the car was in the lane
    x, y = lane_change(N, 0.0, 12.0, at_x_m=100.0, y0_m=LANE_W_M, shift_m=-LANE_W_M)
    _, back = lane_change(N, 0.0, 12.0, at_x_m=190.0, y0_m=0.0, shift_m=LANE_W_M)
    first = track(20, x, y + back)
    x2, y2 = lane_change(N - 40, 0.0, 12.0, at_x_m=200.0, y0_m=0.0, shift_m=LANE_W_M)
    scene = Scene(
        profile_x(N, 60.0, 12.0),
        np.full(N, 2.0 * LANE_W_M),
        objects=[first, track(21, x2, y2, first_frame=40)],
        junctions=False,
        governed=False,
        object_claims={LABELS: objects_table()},
    )
    cfg = AuditConfig()
    sc = dataclasses.replace(cfg.signals, keep_side=keep_side)
    tables = scene.tables()
    events = build_events(tables, sc)
    clusters = build_clusters(events, tables, cfg.clusters)
    swerves = swerve_table(tables, events, clusters, sc, 100)
    lefts = swerves[swerves["behaviour"] == "change_lane_left"]
    assert lefts["members"].tolist() == [2]
    assert lefts["same_lane"].tolist() == [2 if keep_side == "right" else 1]
