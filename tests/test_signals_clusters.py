"""DBSCAN behaviour clusters in a sliding window, merged across windows."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from test_signals_builder import Scene, lane_change, profile_x, track

from audit.config import ClusterConfig, SignalConfig
from audit.errors import ConfigError
from audit.signals import CLUSTER_COLUMNS, EGO_TRACK_ID, build_clusters, build_events
from audit.signals.clusters import empty_clusters
from datalog.vocab import Behaviour


def _lane_changers(
    n: int, starts: list[tuple[int, float]], ego_at_x_m: float | None = None
) -> Scene:
    """Cars entering at frame t0 at x = 100 and changing left at x; the ego optionally too."""
    objects = [track(10, np.full(n, 400.0), np.zeros(n))]  # a stopped car far ahead
    for i, (t0, at_x) in enumerate(starts):
        x, y = lane_change(n - t0, 100.0, 12.0, at_x_m=at_x)
        objects.append(track(20 + i, x, y, first_frame=t0))
    if ego_at_x_m is None:
        ego_x, ego_y = profile_x(n, 0.0, 12.0), np.full(n, -10.0)
    else:
        ego_x, ego_y = lane_change(n, 60.0, 12.0, at_x_m=ego_at_x_m)
    return Scene(ego_x, ego_y, objects=objects, junctions=False, governed=False)


def _clusters(scene: Scene, cfg: ClusterConfig | None = None) -> pd.DataFrame:
    tables = scene.tables()
    return build_clusters(build_events(tables, SignalConfig()), tables, cfg or ClusterConfig())


def _lane_change_clusters(clusters: pd.DataFrame) -> pd.DataFrame:
    changes = (Behaviour.CHANGE_LANE_LEFT.value, Behaviour.CHANGE_LANE_RIGHT.value)
    return clusters[clusters["behaviour"].isin(changes)]


def test_cars_changing_lanes_at_one_spot_form_one_cluster_with_the_ego() -> None:
    scene = _lane_changers(300, [(0, 168.0), (40, 169.5), (80, 171.0)], ego_at_x_m=170.0)
    clusters = _clusters(scene)
    assert list(clusters.columns) == list(CLUSTER_COLUMNS)
    changes = _lane_change_clusters(clusters)
    assert len(changes) == 1  # found in many overlapping windows, merged into one
    cluster = changes.iloc[0]
    assert cluster["behaviour"] == Behaviour.CHANGE_LANE_LEFT
    assert cluster["members"] == 4
    assert cluster["member_ids"] == (EGO_TRACK_ID, 20, 21, 22)
    assert bool(cluster["ego_member"])
    assert 165.0 <= cluster["min_x_m"] <= cluster["max_x_m"] <= 176.0
    assert abs(cluster["heading_rad"]) < 0.05
    assert cluster["junction_id"] == -1
    assert cluster["junction_dist_m"] == np.inf  # the scene has no junctions
    assert cluster["first_frame"] < cluster["last_frame"]


def test_spread_out_lane_changes_need_a_wider_eps() -> None:
    scene = _lane_changers(300, [(0, 150.0), (40, 165.0), (80, 180.0)])
    assert _lane_change_clusters(_clusters(scene)).empty  # the paper's 2.7 m is too tight
    wide = _lane_change_clusters(_clusters(scene, ClusterConfig(eps_m=20.0)))
    assert list(wide["members"]) == [3]


def test_the_window_separates_the_same_spot_in_time() -> None:
    scene = _lane_changers(600, [(0, 170.0), (300, 170.0)])
    assert _lane_change_clusters(_clusters(scene)).empty
    longer = _lane_change_clusters(_clusters(scene, ClusterConfig(window_s=40.0)))
    assert list(longer["members"]) == [2]


def test_min_samples_is_honoured() -> None:
    scene = _lane_changers(300, [(0, 168.0), (40, 169.5)])
    assert list(_lane_change_clusters(_clusters(scene))["members"]) == [2]
    three = dataclasses.replace(ClusterConfig(), min_samples=3)
    assert _lane_change_clusters(_clusters(scene, three)).empty


def test_free_flowing_traffic_gives_no_lane_change_clusters() -> None:
    n = 300
    objects = [track(i, profile_x(n, 10.0 * i, 12.0), np.full(n, 3.2 * (i % 2))) for i in range(6)]
    scene = Scene(profile_x(n, -20.0, 12.0), np.zeros(n), objects=objects, junctions=False)
    assert _lane_change_clusters(_clusters(scene)).empty


def test_no_events_no_clusters_and_bad_config_is_named() -> None:
    tables = _lane_changers(50, []).tables()
    events = build_events(tables, SignalConfig()).iloc[0:0]
    assert build_clusters(events, tables, ClusterConfig()).empty
    assert list(empty_clusters().columns) == list(CLUSTER_COLUMNS)
    with pytest.raises(ConfigError, match="eps_m"):
        build_clusters(events, tables, ClusterConfig(eps_m=0.0))
    with pytest.raises(ConfigError, match="min_samples"):
        build_clusters(events, tables, ClusterConfig(min_samples=0))
