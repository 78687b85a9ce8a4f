"""Behaviour events from hand-built trajectories."""

from __future__ import annotations

import numpy as np
import pandas as pd
from test_signals_builder import (
    JUNCTION_ID,
    LANE_W_M,
    Scene,
    lane_change,
    profile_x,
    track,
    turn_through_junction,
)

from audit.config import SignalConfig
from audit.signals import EGO_TRACK_ID, EVENT_COLUMNS, build_events
from datalog.vocab import Behaviour


def _events(scene: Scene, cfg: SignalConfig | None = None) -> pd.DataFrame:
    return build_events(scene.tables(), cfg or SignalConfig())


def _of(events: pd.DataFrame, track_id: int) -> list[str]:
    return list(events[events["track_id"] == track_id].sort_values("first_frame")["behaviour"])


def test_columns_and_the_ego_is_a_track() -> None:
    n = 100
    events = _events(Scene(profile_x(n, 0.0, 10.0), np.zeros(n), junctions=False))
    assert list(events.columns) == list(EVENT_COLUMNS)
    assert list(events["track_id"]) == [EGO_TRACK_ID]
    assert bool(events["is_ego"].iloc[0])
    assert events["behaviour"].iloc[0] == Behaviour.LANE_FOLLOW
    assert (events["first_frame"].iloc[0], events["last_frame"].iloc[0]) == (0, n - 1)


def test_lane_changes_left_and_right_outside_junctions() -> None:
    n = 200
    left_x, left_y = lane_change(n, 0.0, 12.0, at_x_m=80.0)
    right_x, right_y = lane_change(n, 0.0, 12.0, at_x_m=80.0, y0_m=LANE_W_M, shift_m=-LANE_W_M)
    scene = Scene(
        profile_x(n, 0.0, 12.0),
        np.full(n, -10.0),
        objects=[track(1, left_x, left_y), track(2, right_x, right_y)],
        junctions=False,
    )
    events = _events(scene)
    assert _of(events, 1) == ["lane_follow", "change_lane_left", "lane_follow"]
    assert _of(events, 2) == ["lane_follow", "change_lane_right", "lane_follow"]
    change = events[events["behaviour"] == Behaviour.CHANGE_LANE_LEFT].iloc[0]
    # it starts near where the shift begins, not a window earlier
    assert 78.0 <= change["start_x_m"] <= 86.0
    assert change["lateral_offset_m"] > 0.6 * LANE_W_M  # most of the shift lies inside
    assert _of(events, EGO_TRACK_ID) == ["lane_follow"]


def test_a_half_lane_drift_or_a_curve_is_no_lane_change() -> None:
    n = 200
    drift_x, drift_y = lane_change(n, 0.0, 12.0, at_x_m=80.0, shift_m=1.2)
    # a circular arc of radius 150 m: large sideways offset against the start heading
    theta = np.arange(n) * 12.0 * 0.1 / 150.0
    arc_x, arc_y = 150.0 * np.sin(theta), 150.0 * (1 - np.cos(theta)) + 20.0
    scene = Scene(
        profile_x(n, 0.0, 12.0),
        np.full(n, -10.0),
        objects=[track(1, drift_x, drift_y), track(2, arc_x, arc_y)],
        junctions=False,
    )
    events = _events(scene)
    assert _of(events, 1) == ["lane_follow"]
    assert _of(events, 2) == ["lane_follow"]


def test_turns_and_straight_through_the_junction() -> None:
    n = 200
    lx, ly = turn_through_junction(n, 8.0, left=True)
    rx, ry = turn_through_junction(n, 8.0, left=False)
    scene = Scene(
        profile_x(n, 40.0, 8.0),
        np.full(n, -1.6),
        objects=[track(1, lx, ly), track(2, rx, ry)],
    )
    events = _events(scene)
    assert _of(events, 1) == ["lane_follow", "turn_left", "lane_follow"]
    assert _of(events, 2) == ["lane_follow", "turn_right", "lane_follow"]
    assert _of(events, EGO_TRACK_ID) == ["lane_follow", "straight", "lane_follow"]
    through = events[events["behaviour"].isin(["turn_left", "turn_right", "straight"])]
    assert set(through["junction_id"]) == {JUNCTION_ID}
    assert set(events[events["behaviour"] == "lane_follow"]["junction_id"]) == {-1}
    left = through[through["track_id"] == 1].iloc[0]
    assert abs(left["heading_change_rad"] - np.pi / 2) < 0.1
    # the traversal starts at the polygon's edge
    assert 90.0 <= left["start_x_m"] <= 91.0


def test_stop_needs_a_stand_of_the_lookahead() -> None:
    n = 120
    long_x = np.r_[profile_x(40, 0.0, 10.0), np.full(40, 39.0), profile_x(40, 39.0, 10.0)]
    short_x = np.r_[profile_x(55, 0.0, 10.0), np.full(5, 54.0), profile_x(60, 54.0, 10.0)]
    scene = Scene(
        profile_x(n, 0.0, 10.0),
        np.full(n, -10.0),
        objects=[track(1, long_x, np.zeros(n)), track(2, short_x, np.full(n, 5.0))],
        junctions=False,
    )
    cfg = SignalConfig(lookahead_s=1.5)
    events = _events(scene, cfg)
    assert _of(events, 1) == ["lane_follow", "stop", "lane_follow"]
    stop = events[events["behaviour"] == "stop"].iloc[0]
    assert stop["mean_speed_mps"] < cfg.stop_speed_mps
    assert _of(events, 2) == ["lane_follow"]


def test_non_vehicles_have_no_events_and_gaps_split_tracks() -> None:
    n = 100
    walker = track(5, np.full(n, 30.0), np.linspace(-5, 5, n), classification=4)
    car = track(6, profile_x(n, 0.0, 10.0), np.full(n, 5.0))
    gapped = pd.concat([car.iloc[:30], car.iloc[60:]])
    scene = Scene(profile_x(n, 0.0, 10.0), np.zeros(n), objects=[walker, gapped], junctions=False)
    events = _events(scene)
    assert 5 not in set(events["track_id"])
    spans = events[events["track_id"] == 6][["first_frame", "last_frame"]].to_numpy().tolist()
    assert spans == [[0, 29], [60, 99]]
