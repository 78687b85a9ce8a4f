"""Obstacle facts: lane-change clusters, the swerve signature around them, and the region
where whatever they avoided should be claimed.

Every lane-change cluster is looked at in its travel frame (along its `heading_rad`, lateral
positive to the left), over its frames held `obstacle_hold_s` past its last event:

- The vacated band is the lateral position its members held before their change (the median
  of their pre-change laterals) +- `lane_half_width_m`; `swerve_same_lane` counts the members
  that came from it. Traffic avoiding something leaves one lane; members from different
  lanes are no swerve around one thing.
- A is the farthest point along at which a vehicle left the band (the end of its lane change)
  while the cluster is active. A vehicle that moves (at least `go_speed_mps`, heading within
  `lead_max_heading_deg` of the cluster) and stays in the band from at or before A to
  `swerve_pass_m` past A drove through where the others left: `swerve_lane_used`. Keeping
  right after an overtaking vacates the left lane while others keep using it; a blocked lane
  stays empty past the obstacle.
- The re-entry is the first point past A where a vehicle moves into the band: traffic
  returning past the obstacle. The obstacle region runs along the band from the cluster's box
  to the re-entry, or to `region_max_m` past the box where none is seen, `region_margin_m`
  wider on both sides; `claimed_object_ahead` searches it. Drivers start lane changes at very
  different distances before an obstacle, so where they swerve and rejoin bounds it better
  than where they start.
- The estimated obstacle position is midway between A and the re-entry, or, without one,
  `region_ahead_m` past the box (as before the re-entry was looked for).
  `region_observed` holds while the ego is within `object_range_m` of it: a claim stream
  could have seen the obstacle then, and not before.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from audit.config import SignalConfig
from audit.ingest.tables import LogTables
from audit.signals.events import smoothed_poses
from audit.signals.geometry import to_local, wrap_rad
from audit.signals.tracks import BLOCKER_CLASSES, build_tracks, frame_period_s
from datalog.vocab import Behaviour

Row = tuple[int | str, ...]
LANE_CHANGES = (Behaviour.CHANGE_LANE_LEFT.value, Behaviour.CHANGE_LANE_RIGHT.value)

# Columns of the swerve table (one row per lane-change cluster, keyed by cluster_id); the
# along / lateral ones are in the cluster's travel frame (map origin, heading_rad).
SWERVE_COLUMNS: tuple[str, ...] = (
    "cluster_id",
    "band_lat_m",  # centre of the vacated band
    "same_lane",  # members that came from the vacated band
    "left_at_m",  # A: farthest point along where a vehicle left the band
    "reentry_m",  # first point past A where traffic moves back into the band; NaN: none seen
    "region_lo_m",  # the obstacle region along ...
    "region_hi_m",
    "region_lat_lo_m",  # ... and across
    "region_lat_hi_m",
    "obstacle_x_m",  # the estimated obstacle position (map frame)
    "obstacle_y_m",
    "lane_used_by",  # tuple[int, ...]: vehicles that drove on through the band past A
)


def obstacle_facts(
    tables: LogTables,
    events: pd.DataFrame,
    clusters: pd.DataFrame,
    sc: SignalConfig,
    selected: np.ndarray,
    hold: int,
    ego_xy_m: tuple[np.ndarray, np.ndarray],
) -> dict[str, list[Row]]:
    """Rows of the obstacle predicates (lane_change_cluster, claimed_object_ahead,
    region_observed, ego_in_cluster, swerve_same_lane, swerve_lane_used)."""
    swerves = swerve_table(tables, events, clusters, sc, hold)
    lane_changes = with_swerves(clusters[clusters["behaviour"].isin(LANE_CHANGES)], swerves)
    return {
        "lane_change_cluster": _lane_change_clusters(lane_changes, selected, hold),
        "claimed_object_ahead": _claimed_objects_ahead(tables, lane_changes, sc, selected, hold),
        "region_observed": _regions_observed(ego_xy_m, lane_changes, sc, selected, hold),
        "ego_in_cluster": _ego_in_cluster(clusters, selected, hold),
        "swerve_same_lane": [
            (int(c), int(n)) for c, n in zip(swerves["cluster_id"], swerves["same_lane"])
        ],
        "swerve_lane_used": [
            (int(c), int(v))
            for c, used in zip(swerves["cluster_id"], swerves["lane_used_by"])
            for v in used
        ],
    }


# --- the swerve signature --------------------------------------------------------------------


def empty_swerves() -> pd.DataFrame:
    return pd.DataFrame({c: pd.Series(dtype=_dtype(c)) for c in SWERVE_COLUMNS})


def with_swerves(clusters: pd.DataFrame, swerves: pd.DataFrame) -> pd.DataFrame:
    """Clusters with the swerve columns of theirs (NaN / empty where a cluster has none)."""
    out = clusters.merge(swerves, on="cluster_id", how="left")
    out["lane_used_by"] = [v if isinstance(v, tuple) else () for v in out["lane_used_by"]]
    out.index = clusters.index
    return out


def swerve_table(
    tables: LogTables, events: pd.DataFrame, clusters: pd.DataFrame, sc: SignalConfig, hold: int
) -> pd.DataFrame:
    """The swerve signature of every lane-change cluster (SWERVE_COLUMNS; see the module doc)."""
    lane_changes = clusters[clusters["behaviour"].isin(LANE_CHANGES)]
    if lane_changes.empty or events.empty:
        return empty_swerves()
    tracks = build_tracks(tables, sc, vehicles_only=True)
    x, y, yaw = smoothed_poses(tracks, sc, frame_period_s(tables))
    moving = pd.DataFrame(
        {
            "frame": tracks["frame"].to_numpy(np.int64),
            "track_id": tracks["track_id"].to_numpy(np.int64),
            "segment": tracks["segment"].to_numpy(np.int64),
            "x_m": x,
            "y_m": y,
            "yaw_rad": yaw,
            "moving": tracks["speed_mps"].to_numpy(np.float64) >= sc.go_speed_mps,
        }
    )
    changes = events[events["behaviour"].isin(LANE_CHANGES)]
    rows = [_swerve_row(c, events, changes, moving, sc, hold) for _, c in lane_changes.iterrows()]
    return pd.DataFrame(rows, columns=list(SWERVE_COLUMNS)).astype(
        {c: _dtype(c) for c in SWERVE_COLUMNS}
    )


def _swerve_row(
    cluster: pd.Series,
    events: pd.DataFrame,
    changes: pd.DataFrame,
    tracks: pd.DataFrame,
    sc: SignalConfig,
    hold: int,
) -> dict[str, object]:
    heading, box_along, box_lat = _box_in_travel_frame(cluster)
    members = events[events["event_id"].isin(list(cluster["event_ids"]))]
    _, pre_lat = _local(members["start_x_m"], members["start_y_m"], heading)
    band = float(np.median(pre_lat))
    in_band = np.abs(pre_lat - band) <= sc.lane_half_width_m
    same_lane = len(np.unique(members["track_id"].to_numpy(np.int64)[in_band]))
    lo_frame, hi_frame = int(cluster["first_frame"]), int(cluster["last_frame"]) + hold
    box_hi = float(box_along.max())
    # A: where the last vehicle that left the band finished leaving it (members or not)
    start_along, start_lat = _local(changes["start_x_m"], changes["start_y_m"], heading)
    end_along, end_lat = _local(changes["end_x_m"], changes["end_y_m"], heading)
    leaves = (
        (np.abs(start_lat - band) <= sc.lane_half_width_m)
        & (np.abs(end_lat - band) > sc.lane_half_width_m)
        & (changes["last_frame"].to_numpy(np.int64) >= lo_frame)
        & (changes["first_frame"].to_numpy(np.int64) <= hi_frame)
        & (start_along >= float(box_along.min()) - sc.region_margin_m)
        & (start_along <= box_hi + sc.region_max_m)
    )
    member_end_along, _ = _local(members["end_x_m"], members["end_y_m"], heading)
    left_at = float(max(member_end_along.max(), end_along[leaves].max(initial=-np.inf)))
    active = tracks[(tracks["frame"] >= lo_frame) & (tracks["frame"] <= hi_frame)]
    along, lat = _local(active["x_m"], active["y_m"], heading)
    same_way = np.abs(wrap_rad(active["yaw_rad"].to_numpy(np.float64) - heading)) < np.deg2rad(
        sc.lead_max_heading_deg
    )
    banded = same_way & (np.abs(lat - band) <= sc.lane_half_width_m)
    used_by = _through_traffic(active, along, banded, left_at, sc.swerve_pass_m)
    reentry = _first_reentry(active, along, banded, left_at, box_hi + sc.region_max_m)
    far = reentry if np.isfinite(reentry) else box_hi + sc.region_max_m
    estimate = (left_at + reentry) / 2.0 if np.isfinite(reentry) else box_hi + sc.region_ahead_m
    ox, oy = _to_map(estimate, band, heading)
    return {
        "cluster_id": int(cluster["cluster_id"]),
        "band_lat_m": band,
        "same_lane": same_lane,
        "left_at_m": left_at,
        "reentry_m": reentry,
        "region_lo_m": float(box_along.min()),
        "region_hi_m": max(far, box_hi),
        "region_lat_lo_m": min(float(box_lat.min()), band - sc.lane_half_width_m)
        - sc.region_margin_m,
        "region_lat_hi_m": max(float(box_lat.max()), band + sc.lane_half_width_m)
        + sc.region_margin_m,
        "obstacle_x_m": ox,
        "obstacle_y_m": oy,
        "lane_used_by": used_by,
    }


def _through_traffic(
    active: pd.DataFrame, along: np.ndarray, banded: np.ndarray, left_at: float, pass_m: float
) -> tuple[int, ...]:
    """Vehicles that stay in the band, moving, from at or before A to pass_m past it."""
    seg = active["segment"].to_numpy(np.int64)
    # runs of consecutive in-band rows of one segment (rows are sorted by segment, frame)
    new = np.ones(len(seg), dtype=bool)
    new[1:] = (seg[1:] != seg[:-1]) | (banded[1:] != banded[:-1])
    run = np.cumsum(new) - 1
    if not banded.any():
        return ()
    pick = banded
    frame = pd.DataFrame(
        {
            "run": run[pick],
            "track_id": active["track_id"].to_numpy(np.int64)[pick],
            "along": along[pick],
            "moving_past": (along[pick] >= left_at + pass_m)
            & active["moving"].to_numpy(bool)[pick],
        }
    )
    runs = frame.groupby("run").agg(
        track_id=("track_id", "first"),
        lo=("along", "min"),
        hi=("along", "max"),
        moving_past=("moving_past", "any"),
    )
    through = runs[(runs["lo"] <= left_at) & (runs["hi"] >= left_at + pass_m) & runs["moving_past"]]
    return tuple(sorted({int(v) for v in through["track_id"]}))


def _first_reentry(
    active: pd.DataFrame, along: np.ndarray, banded: np.ndarray, left_at: float, limit: float
) -> float:
    """The first point past A (and at most `limit`) where a moving vehicle enters the band."""
    seg = active["segment"].to_numpy(np.int64)
    enters = np.zeros(len(seg), dtype=bool)
    enters[1:] = banded[1:] & ~banded[:-1] & (seg[1:] == seg[:-1])
    enters &= active["moving"].to_numpy(bool) & (along > left_at) & (along <= limit)
    return float(along[enters].min()) if enters.any() else float("nan")


# --- facts -----------------------------------------------------------------------------------


def cluster_frames(cluster: pd.Series, selected: np.ndarray) -> np.ndarray:
    lo = max(int(cluster["first_frame"]), 0)
    hi = min(int(cluster["last_frame"]), len(selected) - 1)
    frames = np.arange(lo, hi + 1, dtype=np.int64)
    return frames[selected[frames]] if len(frames) else frames


def _held_frames(cluster: pd.Series, selected: np.ndarray, hold: int) -> np.ndarray:
    """A lane-change cluster's frames, held `hold` frames past its last event: whatever the
    traffic avoided is still there after the last car has swerved."""
    return cluster_frames(_held(cluster, hold), selected)


def _held(cluster: pd.Series, hold: int) -> pd.Series:
    """The cluster with its frame range extended `hold` frames past its last event."""
    held = cluster.copy()
    held["last_frame"] = int(cluster["last_frame"]) + hold
    return held


def _lane_change_clusters(clusters: pd.DataFrame, selected: np.ndarray, hold: int) -> list[Row]:
    out: list[Row] = []
    for _, cluster in clusters[clusters["behaviour"].isin(LANE_CHANGES)].iterrows():
        c, b, m = int(cluster["cluster_id"]), str(cluster["behaviour"]), int(cluster["members"])
        out += [(int(f), c, b, m) for f in _held_frames(cluster, selected, hold)]
    return out


def _ego_in_cluster(clusters: pd.DataFrame, selected: np.ndarray, hold: int) -> list[Row]:
    out: list[Row] = []
    # lane-follow clusters chain along every road the ego drives and mean nothing to a rule
    mine = clusters["ego_member"] & (clusters["behaviour"] != Behaviour.LANE_FOLLOW.value)
    for _, cluster in clusters[mine].iterrows():
        c = int(cluster["cluster_id"])
        held = hold if cluster["behaviour"] in LANE_CHANGES else 0
        out += [(int(f), c) for f in _held_frames(cluster, selected, held)]
    return out


def _claimed_objects_ahead(
    tables: LogTables, clusters: pd.DataFrame, sc: SignalConfig, selected: np.ndarray, hold: int
) -> list[Row]:
    out: list[Row] = []
    lane_changes = clusters[clusters["behaviour"].isin(LANE_CHANGES)]
    for source, claims in tables.object_claims.items():
        if claims.empty or lane_changes.empty:
            continue
        obstacle = claims[
            (claims["speed_mps"] < sc.stop_speed_mps)
            | claims["classification"].isin(BLOCKER_CLASSES)
        ]
        for _, cluster in lane_changes.iterrows():
            out += _objects_in_region(obstacle, _held(cluster, hold), sc, selected, str(source))
    return out


def _box_in_travel_frame(cluster: pd.Series) -> tuple[float, np.ndarray, np.ndarray]:
    """The cluster's heading and its location box's 4 corners (along, lateral) in that
    heading's frame."""
    heading = float(cluster["heading_rad"])
    corners_x = np.array([cluster["min_x_m"], cluster["max_x_m"]] * 2, dtype=np.float64)
    corners_y = np.array([cluster["min_y_m"]] * 2 + [cluster["max_y_m"]] * 2, dtype=np.float64)
    along, lat = to_local(corners_x, corners_y, np.full(4, heading))
    return heading, along, lat


def _region(cluster: pd.Series, sc: SignalConfig) -> tuple[float, float, float, float]:
    """(along_lo, along_hi, lat_lo, lat_hi) of a cluster's obstacle region in its travel
    frame: the swerve columns where the cluster has them, else its box extended
    `region_ahead_m` along and `region_margin_m` sideways."""
    if "region_hi_m" in cluster.index and np.isfinite(float(cluster["region_hi_m"])):
        return (
            float(cluster["region_lo_m"]),
            float(cluster["region_hi_m"]),
            float(cluster["region_lat_lo_m"]),
            float(cluster["region_lat_hi_m"]),
        )
    _, along, lat = _box_in_travel_frame(cluster)
    return (
        float(along.min()),
        float(along.max()) + sc.region_ahead_m,
        float(lat.min()) - sc.region_margin_m,
        float(lat.max()) + sc.region_margin_m,
    )


def region_corners(cluster: pd.Series, sc: SignalConfig) -> np.ndarray:
    """(4, 2) map-frame corners of the obstacle region of a lane-change cluster (the region
    `claimed_object_ahead` searches; see `_region`)."""
    a0, a1, l0, l1 = _region(cluster, sc)
    heading = float(cluster["heading_rad"])
    a = np.array([a0, a1, a1, a0])
    b = np.array([l0, l0, l1, l1])
    c, s_ = np.cos(heading), np.sin(heading)
    return np.stack([a * c - b * s_, a * s_ + b * c], axis=1)


def _obstacle_estimate(cluster: pd.Series, sc: SignalConfig) -> tuple[float, float]:
    """Map point where the cluster's obstacle most likely is (see the module doc)."""
    if "obstacle_x_m" in cluster.index and np.isfinite(float(cluster["obstacle_x_m"])):
        return float(cluster["obstacle_x_m"]), float(cluster["obstacle_y_m"])
    heading, along, lat = _box_in_travel_frame(cluster)
    return _to_map(float(along.max()) + sc.region_ahead_m, float(lat.mean()), heading)


def _regions_observed(
    ego_xy_m: tuple[np.ndarray, np.ndarray],
    clusters: pd.DataFrame,
    sc: SignalConfig,
    selected: np.ndarray,
    hold: int,
) -> list[Row]:
    """(F, C): C's estimated obstacle position is within the ego's object range at F."""
    ego_x, ego_y = ego_xy_m
    out: list[Row] = []
    for _, cluster in clusters[clusters["behaviour"].isin(LANE_CHANGES)].iterrows():
        f = _held_frames(cluster, selected, hold)
        if len(f) == 0:
            continue
        ox, oy = _obstacle_estimate(cluster, sc)
        seen = np.hypot(ego_x[f] - ox, ego_y[f] - oy) <= sc.object_range_m
        c = int(cluster["cluster_id"])
        out += [(int(x), c) for x in np.asarray(f)[seen]]
    return out


def _objects_in_region(
    claims: pd.DataFrame, cluster: pd.Series, sc: SignalConfig, selected: np.ndarray, source: str
) -> list[Row]:
    """Claimed objects in the obstacle region of a cluster, in the cluster's travel frame."""
    f = claims["frame"].to_numpy(np.int64)
    in_range = (f >= cluster["first_frame"]) & (f <= cluster["last_frame"])
    in_range[in_range] = selected[f[in_range]]
    rows = claims[in_range]
    a0, a1, l0, l1 = _region(cluster, sc)
    along, lat = _local(rows["x_m"], rows["y_m"], float(cluster["heading_rad"]))
    hit = rows[(along >= a0) & (along <= a1) & (lat >= l0) & (lat <= l1)]
    c = int(cluster["cluster_id"])
    return [
        (int(fr), source, c, int(o))
        for fr, o in zip(hit["frame"].to_numpy(np.int64), hit["track_id"].to_numpy(np.int64))
    ]


# --- helpers ---------------------------------------------------------------------------------


def _local(x: pd.Series, y: pd.Series, heading: float) -> tuple[np.ndarray, np.ndarray]:
    """Map points (along, lateral) in the frame of `heading` (map origin)."""
    xs, ys = x.to_numpy(np.float64), y.to_numpy(np.float64)
    along, lat = to_local(xs, ys, np.full(len(xs), heading))
    return np.asarray(along, np.float64), np.asarray(lat, np.float64)


def _to_map(along: float, lat: float, heading: float) -> tuple[float, float]:
    c, s_ = np.cos(heading), np.sin(heading)
    return float(along * c - lat * s_), float(along * s_ + lat * c)


def _dtype(column: str) -> str:
    if column == "lane_used_by":
        return "object"
    if column.endswith("_m"):
        return "float64"
    return "int64"
