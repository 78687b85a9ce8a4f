"""Obstacle facts: swerves (several vehicles leave one lane near one place), the signature
around them, and the region where whatever they avoided should be claimed.

A swerve groups lane-change events, not DBSCAN's few-metre clusters of where they start:
drivers leave a blocked lane anywhere from a few metres to over a hundred before it, so one
obstacle spreads their starts over tens of metres. Two lane changes belong to one swerve when
they go the same way (one behaviour, headings within `lead_max_heading_deg`), start in the
same lane (laterals within `lane_half_width_m` of each other), at most `swerve_spread_m` apart
along it and `swerve_gap_s` apart in time; a swerve is a connected group of at least two
vehicles (the ego counts: its lane change is behaviour like any other). A member's later lane
change back the other way, past where its swerve's gap starts, is its return past the obstacle
and joins no swerve. Swerve ids follow the clusters' own.

Every swerve is looked at in its travel frame: the road's direction (the median heading of the
traffic moving its way near the members' starts; a tracker's heading noise on the members alone
would tilt the lane), lateral positive to the left.

- The vacated band is the lateral position its members held before their change (the median of
  their pre-change laterals) +- `lane_half_width_m`; `swerve_same_lane` counts the members that
  came from it, but not those that moved towards the side traffic keeps to (`keep_side`) out of
  it at most `lane_settle_s` after entering it (their previous lane change, or their way
  through a junction, ended that recently): drivers crossing the lanes, returning to their own
  after an overtaking, or settling into their side after a junction pass through a lane they do
  not avoid. Leaving a lane away from the keep side always counts: it needs a reason.
- The band's driven coverage: the road swept by the bodies (their own length) of the vehicles
  that move in the band (at least `go_speed_mps`, heading within `lead_max_heading_deg`) from
  `swerve_persist_s` before the swerve's first frame to as long past its last event: an
  obstacle that traffic avoids lasts that long, and no vehicle drives through it. A standing
  vehicle (the obstacle itself, a queue behind it) sweeps nothing; a vehicle last seen driving
  in the band drove on out of sight at least its stopping distance at `max_stop_decel_mps2`
  (and came from as far behind where it was first seen), so the sensor's range makes no gap.
- The obstacle lies in the first gap of that coverage past the swerve's start at least
  `swerve_min_gap_m` long: from where driving in the band stops (`left_at_m`) to where it
  resumes (`reentry_m`: traffic returning past the obstacle, or any vehicle driving in the band
  beyond it; NaN when none is seen within `region_max_m` of the box: `swerve_open_ended`).
  Where the band is driven on `swerve_pass_m` past where the last member left it, what lies
  beyond is not what they avoided (a keep-right or an overtaking, not an avoidance):
  `swerve_lane_used` names the vehicles that drove on in it.
- The obstacle region runs along the band from the swerve's box to the re-entry (or to
  `region_max_m` past the box where none is seen), `region_margin_m` longer and wider on both
  sides; `claimed_object_ahead` searches it.
- `region_observed` holds while the ego is within `object_range_m` of both ends of the gap
  (where the obstacle can stand): a claim stream could have seen the obstacle then wherever in
  the gap it stands, and not before.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from audit.config import SignalConfig
from audit.ingest.tables import LogTables
from audit.signals.clusters import member_fields
from audit.signals.events import smoothed_poses
from audit.signals.geometry import NO_JUNCTION, to_local, wrap_rad
from audit.signals.tracks import (
    BLOCKER_CLASSES,
    build_tracks,
    frame_period_s,
    frames_for,
)
from datalog.vocab import Behaviour

Row = tuple[int | str, ...]
LANE_CHANGES = (Behaviour.CHANGE_LANE_LEFT.value, Behaviour.CHANGE_LANE_RIGHT.value)
# a vehicle's way through a junction (with a junction id), after which it chooses its lane
JUNCTION_PASSAGES = (
    Behaviour.TURN_LEFT.value,
    Behaviour.TURN_RIGHT.value,
    Behaviour.STRAIGHT.value,
)

# Columns of the swerve table (one row per swerve, keyed by cluster_id like the clusters it
# joins); the first ones are the clusters' own (CLUSTER_COLUMNS but junction_id), the along /
# lateral ones are in the swerve's travel frame (map origin, heading_rad).
SWERVE_COLUMNS: tuple[str, ...] = (
    "cluster_id",  # int64, after the clusters' own ids
    "behaviour",  # str, the lane change of every member
    "first_frame",
    "last_frame",
    "start_ns",
    "end_ns",
    "min_x_m",  # the location box of the members' start locations
    "min_y_m",
    "max_x_m",
    "max_y_m",
    "members",  # distinct vehicles (the ego counts)
    "member_ids",  # tuple[int, ...]
    "event_ids",  # tuple[int, ...]
    "ego_member",  # bool
    "heading_rad",  # circular mean of the members' heading before their change
    "junction_dist_m",  # box to the nearest junction polygon; inf without junctions
    "band_lat_m",  # centre of the vacated band
    "same_lane",  # members that came from the vacated band
    "left_at_m",  # where driving in the band stops past the box (the gap's start)
    "reentry_m",  # where it resumes (the gap's end); NaN: not seen within region_max_m
    "region_lo_m",  # the obstacle region along ...
    "region_hi_m",
    "region_lat_lo_m",  # ... and across
    "region_lat_hi_m",
    "obstacle_x_m",  # the middle of the gap (map frame)
    "obstacle_y_m",
    "lane_used_by",  # tuple[int, ...]: vehicles that drove on through the band (no gap)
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
    region_observed, ego_in_cluster, swerve_same_lane, swerve_lane_used, swerve_open_ended,
    swerve_obstacle_at) and
    the cluster_junction_dist rows of the clusters and the swerves."""
    swerves = swerve_table(tables, events, clusters, sc, hold)
    return {
        "lane_change_cluster": _lane_change_clusters(swerves, selected, hold),
        "cluster_junction_dist": [
            (int(c), round(float(d) * 100.0))
            for table in (clusters, swerves)
            for c, d in zip(table["cluster_id"], table["junction_dist_m"])
            if np.isfinite(d)
        ],
        "claimed_object_ahead": _claimed_objects_ahead(tables, swerves, sc, selected, hold),
        "region_observed": _regions_observed(ego_xy_m, swerves, sc, selected, hold),
        "ego_in_cluster": _ego_in_cluster(clusters, selected, hold)
        + _ego_in_cluster(swerves, selected, hold),
        "swerve_same_lane": [
            (int(c), int(n)) for c, n in zip(swerves["cluster_id"], swerves["same_lane"])
        ],
        "swerve_lane_used": [
            (int(c), int(v))
            for c, used in zip(swerves["cluster_id"], swerves["lane_used_by"])
            for v in used
        ],
        "swerve_obstacle_at": [
            (int(c), round(float(x) * 100.0), round(float(y) * 100.0))
            for c, x, y in zip(
                swerves["cluster_id"], swerves["obstacle_x_m"], swerves["obstacle_y_m"]
            )
            if np.isfinite(x) and np.isfinite(y)
        ],
        "swerve_open_ended": [
            (int(c),)
            for c, r, used in zip(
                swerves["cluster_id"], swerves["reentry_m"], swerves["lane_used_by"]
            )
            if np.isnan(r) and not used
        ],
    }


# --- swerves ---------------------------------------------------------------------------------


def empty_swerves() -> pd.DataFrame:
    return pd.DataFrame({c: pd.Series(dtype=_dtype(c)) for c in SWERVE_COLUMNS})


def with_swerves(clusters: pd.DataFrame, swerves: pd.DataFrame) -> pd.DataFrame:
    """The clusters and the swerves in one table (the swerve columns NaN / empty for the
    clusters): what a report looks up by cluster id."""
    out = pd.concat([clusters, swerves], ignore_index=True) if len(swerves) else clusters.copy()
    used = out["lane_used_by"] if "lane_used_by" in out.columns else [()] * len(out)
    out["lane_used_by"] = [v if isinstance(v, tuple) else () for v in used]
    return out


def swerve_table(
    tables: LogTables, events: pd.DataFrame, clusters: pd.DataFrame, sc: SignalConfig, hold: int
) -> pd.DataFrame:
    """Every swerve and its signature (SWERVE_COLUMNS; see the module doc). `hold` is kept for
    the callers: the coverage runs `swerve_persist_s` around a swerve, whatever it is."""
    del hold
    changes = events[
        events["behaviour"].isin(LANE_CHANGES) & (events["junction_id"] == NO_JUNCTION)
    ]
    if len(changes) < 2:
        return empty_swerves()
    tracks = build_tracks(tables, sc, vehicles_only=True)
    x, y, yaw = smoothed_poses(tracks, sc, frame_period_s(tables))
    segment = tracks["segment"].to_numpy(np.int64)
    speed = tracks["speed_mps"].to_numpy(np.float64)
    # a vehicle seen driving drove on out of sight (and came from behind where it was first
    # seen): at least its stopping distance at the strongest plausible braking
    unseen_m = speed**2 / (2.0 * sc.max_stop_decel_mps2)
    moving = pd.DataFrame(
        {
            "frame": tracks["frame"].to_numpy(np.int64),
            "track_id": tracks["track_id"].to_numpy(np.int64),
            "segment": segment,
            "x_m": x,
            "y_m": y,
            "yaw_rad": yaw,
            "length_m": tracks["length_m"].to_numpy(np.float64),
            "moving": speed >= sc.go_speed_mps,
            "before_m": np.where(np.r_[True, segment[1:] != segment[:-1]], unseen_m, 0.0),
            "after_m": np.where(np.r_[segment[1:] != segment[:-1], True], unseen_m, 0.0),
        }
    )
    persist = frames_for(sc.swerve_persist_s, frame_period_s(tables))

    def swerves_of(candidates: pd.DataFrame) -> list[dict[str, Any]]:
        return [
            _swerve_row(candidates.iloc[m], tables, moving, sc, persist)
            for m in _swerve_groups(candidates, sc)
        ]

    changes = changes.assign(settling=_settling(changes, events, sc))
    # a swerve's members come back into the lane past the obstacle: those returns are no
    # swerve of their own (leaving the lane they had swerved into), so they are found first
    rows = swerves_of(changes)
    returns = _returns(changes, rows)
    if returns.any():
        rows = swerves_of(changes[~returns])
    if not rows:
        return empty_swerves()
    first_id = int(clusters["cluster_id"].max()) + 1 if len(clusters) else 0
    rows.sort(key=lambda r: (int(r["start_ns"]), str(r["behaviour"])))
    for k, row in enumerate(rows):
        row["cluster_id"] = first_id + k
    return pd.DataFrame(rows, columns=list(SWERVE_COLUMNS)).astype(
        {c: _dtype(c) for c in SWERVE_COLUMNS}
    )


def _settling(changes: pd.DataFrame, events: pd.DataFrame, sc: SignalConfig) -> np.ndarray:
    """Lane changes towards the side traffic keeps to (`keep_side`; either way where "none")
    out of a lane the vehicle had entered at most `lane_settle_s` before: its previous
    manoeuvre (a lane change, or its way through a junction) ended that recently. It was
    passing through that lane (crossing the lanes, back to its own after an overtaking) or
    settling into its side after the junction, as drivers do by default, not driving in it:
    leaving it, it avoided nothing there. A change away from the keep side needs a reason (an
    overtaking, or something in the lane), however briefly the vehicle was in it."""
    moves = events[events["behaviour"].isin((*LANE_CHANGES, *JUNCTION_PASSAGES))]
    moves = moves[moves["behaviour"].isin(LANE_CHANGES) | (moves["junction_id"] != NO_JUNCTION)]
    ends: dict[int, np.ndarray] = {
        int(t): np.sort(g["end_ns"].to_numpy(np.int64)) for t, g in moves.groupby("track_id")
    }
    window = round(sc.lane_settle_s * 1e9)
    out = np.zeros(len(changes), dtype=bool)
    toward = {
        "right": changes["behaviour"].to_numpy(str) == Behaviour.CHANGE_LANE_RIGHT.value,
        "left": changes["behaviour"].to_numpy(str) == Behaviour.CHANGE_LANE_LEFT.value,
    }.get(sc.keep_side, np.ones(len(changes), dtype=bool))
    tracks = changes["track_id"].to_numpy(np.int64)
    starts = changes["start_ns"].to_numpy(np.int64)
    for i, (t, start) in enumerate(zip(tracks.tolist(), starts.tolist())):
        before = ends.get(t)
        if before is None:
            continue
        k = int(np.searchsorted(before, start, side="right")) - 1  # the last one ended by then
        out[i] = k >= 0 and start - int(before[k]) <= window
    settling: np.ndarray = out & toward
    return settling


def _returns(changes: pd.DataFrame, swerves: list[dict[str, Any]]) -> np.ndarray:
    """Lane changes that take a member of a swerve with a gap (not an open lane) back the way
    it swerved, once past where the gap starts: its return past the obstacle, not a new
    avoidance."""
    out = np.zeros(len(changes), dtype=bool)
    track = changes["track_id"].to_numpy(np.int64)
    way = changes["behaviour"].to_numpy(str)
    start_ns = changes["start_ns"].to_numpy(np.int64)
    for swerve in swerves:
        if swerve["lane_used_by"]:
            continue
        heading = float(swerve["heading_rad"])
        along, _ = _local(changes["start_x_m"], changes["start_y_m"], heading)
        out |= (
            np.isin(track, list(swerve["member_ids"]))
            & (way != swerve["behaviour"])
            & (start_ns > int(swerve["start_ns"]))
            & (along >= float(swerve["left_at_m"]))
        )
    return out


def _swerve_groups(changes: pd.DataFrame, sc: SignalConfig) -> list[np.ndarray]:
    """Positions (in `changes`) of the lane changes of each swerve: connected groups of
    changes that go the same way from one lane near one place (see the module doc), each of
    at least two vehicles."""
    n = len(changes)
    if n < 2:
        return []
    behaviour = changes["behaviour"].to_numpy(str)
    heading = changes["start_yaw_rad"].to_numpy(np.float64)
    sx = changes["start_x_m"].to_numpy(np.float64)
    sy = changes["start_y_m"].to_numpy(np.float64)
    start_ns = changes["start_ns"].to_numpy(np.int64)
    i, j = np.triu_indices(n, k=1)
    mean = heading[i] + wrap_rad(heading[j] - heading[i]) / 2.0
    along, lat = to_local(sx[j] - sx[i], sy[j] - sy[i], mean)
    linked = (
        (behaviour[i] == behaviour[j])
        & (np.abs(wrap_rad(heading[j] - heading[i])) < np.deg2rad(sc.lead_max_heading_deg))
        & (np.abs(lat) <= sc.lane_half_width_m)
        & (np.abs(along) <= sc.swerve_spread_m)
        & (np.abs(start_ns[j] - start_ns[i]) <= round(sc.swerve_gap_s * 1e9))
    )
    links = coo_matrix((np.ones(int(linked.sum())), (i[linked], j[linked])), shape=(n, n))
    _, component = connected_components(links, directed=False)
    track = changes["track_id"].to_numpy(np.int64)
    out = []
    for c in np.unique(component):
        members = np.flatnonzero(component == c)
        if len(np.unique(track[members])) >= 2:
            out.append(members)
    return out


def _swerve_row(
    members: pd.DataFrame,
    tables: LogTables,
    tracks: pd.DataFrame,
    sc: SignalConfig,
    persist: int,
) -> dict[str, Any]:
    first, last = int(members["first_frame"].min()), int(members["last_frame"].max())
    active = tracks[(tracks["frame"] >= first - persist) & (tracks["frame"] <= last + persist)]
    sx, sy = members["start_x_m"], members["start_y_m"]
    heading = _road_heading(members, active, sc)
    start_along, pre_lat = _local(sx, sy, heading)
    end_along, _ = _local(members["end_x_m"], members["end_y_m"], heading)
    band = float(np.median(pre_lat))
    # members that had only just entered the band (passing through, or choosing their lane
    # after a junction) did not avoid anything in it
    in_band = np.abs(pre_lat - band) <= sc.lane_half_width_m
    in_band &= ~members["settling"].to_numpy(bool)
    same_lane = len(np.unique(members["track_id"].to_numpy(np.int64)[in_band]))
    box_lo, box_hi = float(start_along.min()), float(start_along.max())
    reach = box_hi + sc.region_max_m
    along, lat = _local(active["x_m"], active["y_m"], heading)
    same_way = np.abs(wrap_rad(active["yaw_rad"].to_numpy(np.float64) - heading)) < np.deg2rad(
        sc.lead_max_heading_deg
    )
    driving = same_way & (np.abs(lat - band) <= sc.lane_half_width_m)
    driving &= active["moving"].to_numpy(bool)
    spans = _driven_spans(active, along, driving)
    left_at, reentry = _first_gap(spans, box_lo, sc.swerve_min_gap_m)
    # driven on well past where the last member left the lane: whatever lies beyond is not
    # what they avoided (and nothing stands where traffic drove)
    swerved_by = float(end_along.max()) + sc.swerve_pass_m
    used = left_at >= min(reach, swerved_by)
    if used or not reentry <= reach:
        reentry = float("nan")
    far = reentry if np.isfinite(reentry) else reach
    ids = active["track_id"].to_numpy(np.int64)
    used_by = tuple(sorted({int(v) for v in ids[driving & (along > swerved_by)]})) if used else ()
    ox, oy = _to_map((left_at + far) / 2.0, band, heading)
    return {
        **member_fields(lambda column: members[column].to_numpy(), tables),
        "heading_rad": heading,
        "band_lat_m": band,
        "same_lane": same_lane,
        "left_at_m": min(left_at, reach),
        "reentry_m": reentry,
        "region_lo_m": box_lo - sc.region_margin_m,
        "region_hi_m": max(far, box_hi) + sc.region_margin_m,
        "region_lat_lo_m": band - sc.lane_half_width_m - sc.region_margin_m,
        "region_lat_hi_m": band + sc.lane_half_width_m + sc.region_margin_m,
        "obstacle_x_m": ox,
        "obstacle_y_m": oy,
        "lane_used_by": used_by,
    }


def _road_heading(members: pd.DataFrame, active: pd.DataFrame, sc: SignalConfig) -> float:
    """The direction of the road the swerve is on: the median heading of the (smoothed) rows
    of every vehicle moving its way within `region_ahead_m` of the members' starts. The
    members' own headings alone carry a tracker's heading noise, a degree of which tilts the
    vacated lane by a metre over fifty."""
    yaw = members["start_yaw_rad"].to_numpy(np.float64)
    rough = float(np.arctan2(np.sin(yaw).mean(), np.cos(yaw).mean()))
    ax, ay = active["x_m"].to_numpy(np.float64), active["y_m"].to_numpy(np.float64)
    near = np.zeros(len(active), dtype=bool)
    for x0, y0 in zip(members["start_x_m"].to_numpy(np.float64), members["start_y_m"]):
        near |= np.hypot(ax - x0, ay - float(y0)) <= sc.region_ahead_m
    a_yaw = active["yaw_rad"].to_numpy(np.float64)
    pick = (
        near
        & active["moving"].to_numpy(bool)
        & (np.abs(wrap_rad(a_yaw - rough)) < np.deg2rad(sc.lead_max_heading_deg))
    )
    if not pick.any():
        return rough
    # the median: the rows of lane changes (and of turns out of the road) tilt the mean
    return float(rough + np.median(wrap_rad(a_yaw[pick] - rough)))


def _driven_spans(active: pd.DataFrame, along: np.ndarray, driving: np.ndarray) -> np.ndarray:
    """(k, 2) disjoint along-intervals, sorted, that the bodies of vehicles driving in the
    band swept: each driving row its own length, the road between two consecutive driving rows
    of one segment, and the stopping distance beyond where a driving track is lost (and
    behind where it is first seen)."""
    if not driving.any():
        return np.zeros((0, 2))
    half = active["length_m"].to_numpy(np.float64) / 2.0
    seg = active["segment"].to_numpy(np.int64)
    lo = along - half - active["before_m"].to_numpy(np.float64)
    hi = along + half + active["after_m"].to_numpy(np.float64)
    step = np.zeros(len(seg), dtype=bool)
    step[1:] = driving[1:] & driving[:-1] & (seg[1:] == seg[:-1])
    k = np.flatnonzero(step)
    lo = np.r_[lo[driving], np.minimum(lo[k], lo[k - 1])]
    hi = np.r_[hi[driving], np.maximum(hi[k], hi[k - 1])]
    order = np.argsort(lo, kind="stable")
    lo, hi = lo[order], hi[order]
    reach = np.maximum.accumulate(hi)
    new = np.r_[True, lo[1:] > reach[:-1]]
    starts = np.flatnonzero(new)
    ends = np.r_[starts[1:], len(lo)] - 1
    return np.stack([lo[starts], reach[ends]], axis=1)


def _first_gap(spans: np.ndarray, from_m: float, min_gap_m: float) -> tuple[float, float]:
    """The first stretch past `from_m`, at least `min_gap_m` long, that no span covers:
    (start, end); end NaN when nothing is driven beyond it. `spans` are disjoint and sorted."""
    left_at = from_m
    for lo, hi in spans.tolist():
        if hi < left_at:
            continue
        if lo - left_at >= min_gap_m:
            return left_at, float(lo)
        left_at = max(left_at, hi)
    return left_at, float("nan")


# --- facts -----------------------------------------------------------------------------------


def cluster_frames(cluster: pd.Series, selected: np.ndarray) -> np.ndarray:
    lo = max(int(cluster["first_frame"]), 0)
    hi = min(int(cluster["last_frame"]), len(selected) - 1)
    frames = np.arange(lo, hi + 1, dtype=np.int64)
    return frames[selected[frames]] if len(frames) else frames


def _held_frames(cluster: pd.Series, selected: np.ndarray, hold: int) -> np.ndarray:
    """A swerve's (or cluster's) frames, held `hold` frames past its last event: whatever the
    traffic avoided is still there after the last car has swerved."""
    return cluster_frames(_held(cluster, hold), selected)


def _held(cluster: pd.Series, hold: int) -> pd.Series:
    """The cluster with its frame range extended `hold` frames past its last event."""
    held = cluster.copy()
    held["last_frame"] = int(cluster["last_frame"]) + hold
    return held


def _lane_change_clusters(swerves: pd.DataFrame, selected: np.ndarray, hold: int) -> list[Row]:
    out: list[Row] = []
    for _, swerve in swerves.iterrows():
        c, b, m = int(swerve["cluster_id"]), str(swerve["behaviour"]), int(swerve["members"])
        out += [(int(f), c, b, m) for f in _held_frames(swerve, selected, hold)]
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
    tables: LogTables, swerves: pd.DataFrame, sc: SignalConfig, selected: np.ndarray, hold: int
) -> list[Row]:
    out: list[Row] = []
    for source, claims in tables.object_claims.items():
        if claims.empty or swerves.empty:
            continue
        obstacle = claims[
            (claims["speed_mps"] < sc.stop_speed_mps)
            | claims["classification"].isin(BLOCKER_CLASSES)
        ]
        for _, swerve in swerves.iterrows():
            out += _objects_in_region(obstacle, _held(swerve, hold), sc, selected, str(source))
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
    """(along_lo, along_hi, lat_lo, lat_hi) of an obstacle region in its travel frame: the
    swerve columns where the row has them, else its box extended `region_ahead_m` along and
    `region_margin_m` sideways."""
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
    """(4, 2) map-frame corners of the obstacle region of a swerve (the region
    `claimed_object_ahead` searches; see `_region`)."""
    a0, a1, l0, l1 = _region(cluster, sc)
    heading = float(cluster["heading_rad"])
    a = np.array([a0, a1, a1, a0])
    b = np.array([l0, l0, l1, l1])
    c, s_ = np.cos(heading), np.sin(heading)
    return np.stack([a * c - b * s_, a * s_ + b * c], axis=1)


def _gap_ends(swerve: pd.Series, sc: SignalConfig) -> tuple[tuple[float, float], ...]:
    """Map points of both ends of the stretch where the swerve's obstacle can stand."""
    heading, band = float(swerve["heading_rad"]), float(swerve["band_lat_m"])
    lo = float(swerve["left_at_m"])
    hi = float(swerve["region_hi_m"]) - sc.region_margin_m
    return _to_map(lo, band, heading), _to_map(max(lo, hi), band, heading)


def _regions_observed(
    ego_xy_m: tuple[np.ndarray, np.ndarray],
    swerves: pd.DataFrame,
    sc: SignalConfig,
    selected: np.ndarray,
    hold: int,
) -> list[Row]:
    """(F, C): both ends of C's gap are within the ego's object range at F."""
    ego_x, ego_y = ego_xy_m
    out: list[Row] = []
    for _, swerve in swerves.iterrows():
        f = _held_frames(swerve, selected, hold)
        if len(f) == 0:
            continue
        seen = np.ones(len(f), dtype=bool)
        for px, py in _gap_ends(swerve, sc):
            seen &= np.hypot(ego_x[f] - px, ego_y[f] - py) <= sc.object_range_m
        c = int(swerve["cluster_id"])
        out += [(int(x), c) for x in np.asarray(f)[seen]]
    return out


def _objects_in_region(
    claims: pd.DataFrame, cluster: pd.Series, sc: SignalConfig, selected: np.ndarray, source: str
) -> list[Row]:
    """Claimed objects in the obstacle region of a swerve, in its travel frame."""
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
    if column == "behaviour":
        return "str"
    if column in ("lane_used_by", "member_ids", "event_ids"):
        return "object"
    if column == "ego_member":
        return "bool"
    if column.endswith(("_m", "_rad")):
        return "float64"
    return "int64"
