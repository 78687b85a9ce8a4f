"""Per-frame signal facts for the knowledge base: exactly the predicates of `datalog.vocab.SIGNALS`.

Every argument is an int or a str: distances are rounded to integer centimetres, speeds to
integer centimetres per second. Offline the whole log is known, so "keeps standing" and
"crosses the stop line" look into the future (`lookahead_s`, `proceed_horizon_s`).

Choices the predicate docs leave open, fixed here:

- `governed` needs a finite stop-line distance; a light without one emits nothing.
- `ego_waiting` accepts the ego up to `STOP_LINE_OVERSHOOT_M` past the line (it stops on it).
- `lead_proceeds`: the lead is the nearest vehicle ahead in the ego heading frame with
  |lateral| < `lane_half_width_m` and a heading within `lead_max_heading_deg`; its front is
  its centre plus half its length; both facts need a governing light.
- `lead_stopped`: the front vehicle of the standing queue ahead of the ego (consecutive
  standing vehicles in its lane, gaps of at most `QUEUE_GAP_M`), the paper's "first vehicle
  in the lane": the one the light holds.
- `blocker_ahead`: a non-vehicle (UNKNOWN*, PEDESTRIAN, BARRIER) in the ego's path, or a
  standing vehicle in the path that is not heading the ego's way (a car stuck across it); up
  to `blocker_past_line_m` past the stop line (the crosswalk), or `lead_max_dist_m` ahead
  where no light governs. Dist is to the object's near end.
- The junction ahead is the one the ego is inside, else (while governed) the one 3 m past the
  stop line. `cross_moving` counts vehicles within `junction_near_m` of its polygon.
- `claimed_object_ahead` counts only claimed objects that could be an obstacle: standing
  ones, or non-vehicles; a claimed car driving ahead explains no collective lane change.
- `merge_ahead` is never emitted: lane ends are not in the log contract, and estimating them
  from traffic is not done yet.
- `ego_in_cluster` covers every cluster behaviour but LANE_FOLLOW.
- Lane-change clusters (`lane_change_cluster`, their `claimed_object_ahead`,
  `region_observed` and `ego_in_cluster`) stay active `obstacle_hold_s` after their last
  event: whatever the traffic avoided is still there after the last car swerved, and the ego
  often comes within sensor range of it only then.
- The obstacle facts (`lane_change_cluster`, `claimed_object_ahead`, `region_observed`,
  `ego_in_cluster`, `swerve_same_lane`, `swerve_lane_used`) and their region come from
  `audit.signals.obstacle_facts` (see its doc).
- Cluster facts without a frame (`cluster_junction_dist`) are emitted for every cluster
  whatever `frames` says.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pandas as pd

from audit.config import SignalConfig
from audit.errors import IngestError
from audit.ingest.tables import LIGHT_CLAIM_COLUMNS, LogTables
from audit.signals.geometry import (
    NO_JUNCTION,
    crossing_angle_rad,
    distance_to_polygon_m,
    junction_of_points,
    to_local,
    wrap_rad,
)
from audit.signals.governing import STOP_LINE_OVERSHOOT_M, governing_light
from audit.signals.obstacle_facts import cluster_frames as _cluster_frames
from audit.signals.obstacle_facts import obstacle_facts
from audit.signals.tracks import (
    BLOCKER_CLASSES,
    VEHICLE_CLASSES,
    annotate_tracks,
    check_columns,
    ego_track,
    frame_period_s,
    frames_for,
    row_at_or_before,
)
from datalog.vocab import SIGNALS, Behaviour, LightState

Row = tuple[int | str, ...]
STOPPING_MIN_DECEL_MPS2 = 0.5  # ego_stopping: the ego must be braking at least this hard
DECEL_WINDOW_S = 0.3  # claim_turns_in_time: braking now is measured over this
# claim_turns_in_time: a gain of speed under a claim that is the driver going on, not noise (the
# same 0.5 m/s that marks braking, over any time)
SPEED_UP_MPS = 0.5
JUNCTION_PROBE_PAST_LINE_M = 3.0
THROUGH_JUNCTION = (
    Behaviour.STRAIGHT.value,
    Behaviour.TURN_LEFT.value,
    Behaviour.TURN_RIGHT.value,
)


QUEUE_GAP_M = 12.0  # free space between two cars that still makes them one queue


@dataclass(frozen=True)
class _Ego:
    """Per-frame ego state (index = frame) and the light that governs it."""

    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    speed_mps: np.ndarray
    stand: np.ndarray
    stands_ahead: np.ndarray
    s_m: np.ndarray
    junction_id: np.ndarray
    light_id: np.ndarray
    stop_dist_m: np.ndarray  # NaN where no stop line
    junction_ahead: np.ndarray  # -1 none

    @property
    def governed(self) -> np.ndarray:
        out: np.ndarray = (self.light_id != 0) & np.isfinite(self.stop_dist_m)
        return out


def build_facts(
    tables: LogTables,
    events: pd.DataFrame,
    clusters: pd.DataFrame,
    cfg: SignalConfig,
    frames: np.ndarray | None = None,
) -> dict[str, list[Row]]:
    """Rows for every predicate of SIGNALS (an empty list where none holds).

    `frames` restricts the frame-level facts to those frames (uncertainty-invoked reasoning).
    `events` give the obstacle facts where each lane change started and ended
    (`audit.signals.obstacle_facts`).
    """
    sc = cfg
    period_s = frame_period_s(tables)
    selected = _selected(tables.n_frames, frames)
    ego = _ego_state(tables, sc, period_s)
    facts: dict[str, list[Row]] = {name: [] for name in SIGNALS}
    facts["claim_light"] = _claim_light(tables, selected)
    facts["claim_light_soon"] = _claim_light_soon(
        tables,
        selected,
        frames_for(sc.claim_settle_s, period_s),
        frames_for(sc.claim_hold_s, period_s),
    )
    facts["object_source"] = [(str(s),) for s in tables.object_claims]
    facts["governed"] = _governed(ego, selected)
    facts["ego_waiting"] = _ego_waiting(ego, sc, selected)
    proceeds, cross = _crossing(ego, sc, period_s)
    facts["ego_proceeds"] = _ego_proceeds(ego, proceeds, selected)
    facts["claim_turns_in_time"] = _claim_turns_in_time(tables, ego, sc, cross, period_s, selected)
    facts["claim_red_unstoppable"] = _claim_red_unstoppable(tables, ego, sc, selected)
    inside = selected & (ego.junction_id != NO_JUNCTION)
    facts["ego_in_junction"] = _rows(np.flatnonzero(inside), ego.junction_id[inside])
    near, annotated = _objects_near_ego(tables, ego, sc, selected)
    facts["lead_stopped"], facts["lead_proceeds"] = _lead_facts(near, annotated, ego, sc, period_s)
    facts["blocker_ahead"] = _blockers(near, ego, sc)
    facts["cross_moving"] = _cross_moving(near, ego, tables, sc)
    facts["junction_blocked"] = _junction_blocked(near, ego, tables, sc, selected)
    held_ahead = _frames_of(tables.n_frames, facts["blocker_ahead"], facts["junction_blocked"])
    facts["ego_stopping"] = _ego_stopping(ego, sc, period_s, selected, held_ahead)
    facts["cross_flow"] = _cross_flow(clusters, ego, sc, selected)
    hold = frames_for(sc.obstacle_hold_s, period_s)
    facts["cluster_junction_dist"] = [
        (int(c), _cm(d))
        for c, d in zip(clusters["cluster_id"], clusters["junction_dist_m"])
        if np.isfinite(d)
    ]
    facts.update(obstacle_facts(tables, events, clusters, sc, selected, hold, (ego.x_m, ego.y_m)))
    return facts


# --- ego -----------------------------------------------------------------------------------


def _selected(n_frames: int, frames: np.ndarray | None) -> np.ndarray:
    if frames is None:
        return np.ones(n_frames, dtype=bool)
    out = np.zeros(n_frames, dtype=bool)
    idx = np.asarray(frames, dtype=np.int64)
    out[idx[(idx >= 0) & (idx < n_frames)]] = True
    return out


def _ego_state(tables: LogTables, sc: SignalConfig, period_s: float) -> _Ego:
    track = annotate_tracks(ego_track(tables), tables, sc)
    if not np.array_equal(track["frame"].to_numpy(), np.arange(tables.n_frames)):
        raise IngestError(f"{tables.path}: ego odometry frames are not 0..{tables.n_frames - 1}")
    x, y, yaw = (track[c].to_numpy(np.float64) for c in ("x_m", "y_m", "yaw_rad"))
    jid = track["junction_id"].to_numpy(np.int64)
    s_m = track["s_m"].to_numpy(np.float64)
    light_id, stop_dist = governing_light(tables, s_m, jid, yaw, sc.approach_max_m)
    return _Ego(
        x_m=x,
        y_m=y,
        yaw_rad=yaw,
        speed_mps=track["speed_mps"].to_numpy(np.float64),
        stand=track["stand"].to_numpy(bool),
        stands_ahead=track["stands_ahead"].to_numpy(bool),
        s_m=s_m,
        junction_id=jid,
        light_id=light_id,
        stop_dist_m=stop_dist,
        junction_ahead=_junction_ahead(tables, x, y, yaw, jid, light_id, stop_dist, sc),
    )


def _junction_ahead(
    tables: LogTables,
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
    jid: np.ndarray,
    light_id: np.ndarray,
    stop_dist: np.ndarray,
    sc: SignalConfig,
) -> np.ndarray:
    governed = (light_id != 0) & np.isfinite(stop_dist)
    reach = np.where(governed, stop_dist, 0.0) + JUNCTION_PROBE_PAST_LINE_M
    probe = junction_of_points(
        x + reach * np.cos(yaw), y + reach * np.sin(yaw), tables.junctions, sc.junction_near_m
    )
    return np.where(jid != NO_JUNCTION, jid, np.where(governed, probe, NO_JUNCTION))


def _governed(ego: _Ego, selected: np.ndarray) -> list[Row]:
    pick = selected & ego.governed
    return _rows(np.flatnonzero(pick), ego.light_id[pick], _cm_array(ego.stop_dist_m[pick]))


def _ego_waiting(ego: _Ego, sc: SignalConfig, selected: np.ndarray) -> list[Row]:
    dist = ego.stop_dist_m
    with np.errstate(invalid="ignore"):
        near_line = (dist >= -STOP_LINE_OVERSHOOT_M) & (dist <= sc.wait_dist_m)
    pick = selected & ego.governed & ego.stands_ahead & near_line
    return _rows(np.flatnonzero(pick), _cm_array(dist[pick]))


def _crossing(ego: _Ego, sc: SignalConfig, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: whether the ego proceeds (moves, and crosses the governing stop line within
    proceed_horizon_s without standing), and the frame of that crossing (-1 where it does not).

    Moving is not standing (stop_speed_mps), not a cruising speed: an ego pulling away from a
    queue behind its lead crosses the line without stopping just as surely; one creeping up
    a queue at red stands again before the line, which the crossing test sees.

    The crossing is an event in the frame's future, seen in the log: near the log's end the
    future is unknown, not "free"."""
    dist = np.where(ego.governed, ego.stop_dist_m, np.inf)
    frames = np.arange(len(dist))
    moving = ~ego.stand & (dist >= 0.0) & (dist <= sc.wait_dist_m)
    # first frame whose travelled arc reaches the stop line (s_m never decreases)
    cross = np.searchsorted(ego.s_m, ego.s_m + np.where(np.isfinite(dist), dist, 0.0))
    in_time = (cross < len(dist)) & (cross - frames <= frames_for(sc.proceed_horizon_s, period_s))
    cross = np.minimum(cross, len(dist) - 1)
    stands = np.r_[0, np.cumsum(ego.stand)]
    no_stop = stands[cross + 1] - stands[frames] == 0
    proceeds = moving & in_time & no_stop
    return proceeds, np.where(proceeds, cross, -1)


def _ego_proceeds(ego: _Ego, proceeds: np.ndarray, selected: np.ndarray) -> list[Row]:
    pick = selected & proceeds
    dist = ego.stop_dist_m[pick]
    return _rows(np.flatnonzero(pick), _cm_array(dist), _cm_array(ego.speed_mps[pick]))


def _braking(ego: _Ego, period_s: float) -> np.ndarray:
    """Per frame: the ego's speed falls by at least STOPPING_MIN_DECEL_MPS2 over the next
    second (the same measure of braking that `ego_stopping` uses)."""
    n = len(ego.speed_mps)
    one_s = np.minimum(np.arange(n) + frames_for(1.0, period_s), n - 1)
    out: np.ndarray = ego.speed_mps - ego.speed_mps[one_s] >= STOPPING_MIN_DECEL_MPS2 * 1.0
    return out


def _decelerating(ego: _Ego, period_s: float) -> np.ndarray:
    """Per frame: the ego slows at STOPPING_MIN_DECEL_MPS2 or more over the DECEL_WINDOW_S up to
    the frame or over the one after it (braking now, however briefly: `_braking` asks it of the
    next second). Both: an ego braking up to a frame where the claim then turns green speeds up
    again right after it, and was braking all the same."""
    n = len(ego.speed_mps)
    frames = np.arange(n)
    w = max(frames_for(DECEL_WINDOW_S, period_s), 1)
    ahead, behind = np.minimum(frames + w, n - 1), np.maximum(frames - w, 0)
    v = ego.speed_mps
    slows_next = v - v[ahead] >= STOPPING_MIN_DECEL_MPS2 * np.maximum(ahead - frames, 1) * period_s
    slowed = v[behind] - v >= STOPPING_MIN_DECEL_MPS2 * np.maximum(frames - behind, 1) * period_s
    out: np.ndarray = slows_next | slowed
    return out


def _cannot_stop(ego: _Ego, decel_mps2: float) -> np.ndarray:
    """Per frame: stopping before the line would take more than decel_mps2."""
    room = np.where(ego.governed, ego.stop_dist_m, np.nan) + STOP_LINE_OVERSHOOT_M
    with np.errstate(divide="ignore", invalid="ignore"):
        out: np.ndarray = (room <= 0.0) | (ego.speed_mps**2 / (2.0 * room) > decel_mps2)
    return out


def _claim_states(claims: pd.DataFrame, n: int) -> np.ndarray:
    """Per frame the claimed state ("" where the stream names no light)."""
    state = np.full(n, "", dtype=object)
    if claims.empty:
        return state
    f = claims["frame"].to_numpy(np.int64)
    ok = claims["has_light"].to_numpy(bool) & (f >= 0) & (f < n)
    state[f[ok]] = claims["state"].astype(str).to_numpy()[ok]
    return state


def _claim_turns_in_time(
    tables: LogTables,
    ego: _Ego,
    sc: SignalConfig,
    cross: np.ndarray,
    period_s: float,
    selected: np.ndarray,
) -> list[Row]:
    """(F, S, State): the ego proceeds at F; before its crossing the claim of S last turns to
    State; on no frame from F to that turn had the ego gone on under the old state (stopping
    would have taken more than comfortable_decel_mps2 while it was not braking, or more than
    max_stop_decel_mps2 even braking); and it did not speed up under the claim (by SPEED_UP_MPS
    or more), except to pull away from a stand within lookahead_s of the turn (drivers
    anticipate a change by that much). Such a driver did what the claim showed it, so its
    crossing after the change contradicts nothing. One that sped up towards the line under the
    red, or came so near it, that fast, without braking, went on under it, whatever the claim
    said next."""
    n = len(cross)
    frames = np.arange(n)
    anticipate = frames_for(sc.lookahead_s, period_s)
    # gone on: stopping would take harder braking than a driver uses for a light, and it is not
    # braking; or more than the hardest (max_stop_decel_mps2) even though it brakes
    gone_on = (_cannot_stop(ego, sc.comfortable_decel_mps2) & ~_decelerating(ego, period_s)) | (
        _cannot_stop(ego, sc.max_stop_decel_mps2)
    )
    committed = np.r_[0, np.cumsum(gone_on & ego.governed)]
    out: list[Row] = []
    for source in sorted(tables.light_claims):
        state = _claim_states(tables.light_claims[source], n)
        turn = np.r_[False, (state[1:] != state[:-1]) & (state[1:] != "") & (state[:-1] != "")]
        last_turn = np.maximum.accumulate(np.where(turn, frames, -1))
        pick = selected & (cross >= 0)
        at = np.where(pick, last_turn[np.maximum(cross, 0)], -1)
        pick &= at > frames
        # it had not gone on under the old state on any frame from F to the turn
        pick &= committed[np.maximum(at, 0)] - committed[frames] == 0
        out += [
            (int(f), source, str(state[at[f]]))
            for f in np.flatnonzero(pick)
            if not _speeds_up_under_claim(ego, min(int(f), int(at[f]) - anticipate), int(at[f]))
        ]
    return out


def _speeds_up_under_claim(ego: _Ego, start: int, turn: int) -> bool:
    """From its slowest speed in [start, turn) to the frame before the claim's turn (the turn's
    own frame may already show the answer to the change), the ego sped up by SPEED_UP_MPS or
    more; pulling away from a stand it still held after `start` does not count (a driver
    anticipates a change by up to the look-ahead: the callers start at most that far back)."""
    start = max(start, 0)
    span = ego.speed_mps[start:turn]
    if len(span) < 2 or ego.stand[start:turn].any():
        return False
    slowest = int(np.argmin(span))
    return float(span[-1] - span[slowest]) >= SPEED_UP_MPS


def _claim_red_unstoppable(
    tables: LogTables, ego: _Ego, sc: SignalConfig, selected: np.ndarray
) -> list[Row]:
    """(F, S): S claims red at F, its red came after its yellow, as a light's does, and began
    where the ego could no longer have stopped before the line at max_stop_decel_mps2 (the
    dilemma zone: a driver who went on at yellow is still going). A red straight after green
    is no light's cycle, so it is never excused here."""
    n = tables.n_frames
    frames = np.arange(n)
    cannot = _cannot_stop(ego, sc.max_stop_decel_mps2)
    out: list[Row] = []
    for source in sorted(tables.light_claims):
        state = _claim_states(tables.light_claims[source], n)
        red = state == LightState.RED.value
        begins = red & np.r_[True, ~red[:-1]]
        began_at = np.maximum.accumulate(np.where(begins, frames, 0))
        after_yellow = state[np.maximum(began_at - 1, 0)] == LightState.YELLOW.value
        pick = selected & red & (began_at > 0) & after_yellow
        pick &= cannot[began_at] & ego.governed[began_at]
        out += [(int(f), source) for f in np.flatnonzero(pick)]
    return out


def _ego_stopping(
    ego: _Ego,
    sc: SignalConfig,
    period_s: float,
    selected: np.ndarray,
    held_ahead: np.ndarray,
) -> list[Row]:
    """(F, Gap_cm): the ego brakes, and comes to a lasting stand Gap_cm before the stop line
    of the same light within stop_horizon_s, without crossing it first, with nothing in its
    way where it stands (`held_ahead`: a blocker, or a road user standing in the junction;
    known on the frames facts were built for).

    Braking at F is required (speed falls by at least `STOPPING_MIN_DECEL_MPS2` over the next
    second, and already over the DECEL_WINDOW_S around F): a car cruising on green towards a
    light that will turn is not stopping yet, though its speed falls within the next second.
    """
    n = len(ego.speed_mps)
    frames = np.arange(n)
    gov = ego.governed
    dist = np.where(gov, ego.stop_dist_m, np.nan)
    # next frame at or after F where the ego stands (n: never)
    stand_idx = np.where(ego.stand, frames, n)
    next_stand = np.minimum.accumulate(stand_idx[::-1])[::-1]
    ok = ~ego.stand & gov & (next_stand < n)
    ok &= next_stand - frames <= frames_for(sc.stop_horizon_s, period_s)
    at = np.minimum(next_stand, n - 1)
    ok &= ego.stands_ahead[at] & (ego.light_id[at] == ego.light_id)
    with np.errstate(invalid="ignore"):
        gap = dist[at]
        ok &= (gap >= -STOP_LINE_OVERSHOOT_M) & (gap <= sc.wait_dist_m)
        ok &= dist <= sc.wait_dist_m
        # the stop line is not crossed on the way: the stand lies no further than the line
        travelled = ego.s_m[at] - ego.s_m
        ok &= travelled <= dist + STOP_LINE_OVERSHOOT_M
    ok &= _braking(ego, period_s) & _decelerating(ego, period_s) & ~held_ahead[at]
    pick = selected & ok
    return _rows(np.flatnonzero(pick), _cm_array(gap[pick]))


def _frames_of(n: int, *facts: list[Row]) -> np.ndarray:
    """Per frame: some row of these frame-level facts holds there."""
    out = np.zeros(n, dtype=bool)
    for rows in facts:
        f = np.asarray([int(r[0]) for r in rows], dtype=np.int64)
        out[f[(f >= 0) & (f < n)]] = True
    return out


# --- road users around the ego ---------------------------------------------------------------


def _objects_near_ego(
    tables: LogTables, ego: _Ego, sc: SignalConfig, selected: np.ndarray
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Annotated road users (all classes) in selected frames within object_range_m of the ego,
    and the full annotated table (for look-aheads along an object's track).

    Adds along_m / lateral_m (ego heading frame), heading_diff_rad, and `row`, the row in the
    full annotated table.
    """
    objects = tables.objects
    if tables.ego_id is not None:
        objects = objects[objects["track_id"] != tables.ego_id]
    objects = objects.sort_values(["track_id", "frame"], kind="stable", ignore_index=True)
    annotated = annotate_tracks(objects, tables, sc)
    frame = annotated["frame"].to_numpy(np.int64)
    ok = (frame >= 0) & (frame < len(selected))
    ok[ok] = selected[frame[ok]]
    near = annotated[ok].copy()
    near["row"] = np.flatnonzero(ok)
    f = near["frame"].to_numpy(np.int64)
    along, lateral = to_local(
        near["x_m"].to_numpy(np.float64) - ego.x_m[f],
        near["y_m"].to_numpy(np.float64) - ego.y_m[f],
        ego.yaw_rad[f],
    )
    near["along_m"], near["lateral_m"] = along, lateral
    near["heading_diff_rad"] = np.abs(
        wrap_rad(near["yaw_rad"].to_numpy(np.float64) - ego.yaw_rad[f])
    )
    return near[np.hypot(along, lateral) <= sc.object_range_m], annotated


def _lead_facts(
    near: pd.DataFrame, full: pd.DataFrame, ego: _Ego, sc: SignalConfig, period_s: float
) -> tuple[list[Row], list[Row]]:
    ahead = near[
        near["classification"].isin(VEHICLE_CLASSES)
        & (near["along_m"] > 0.0)
        & (near["along_m"] <= sc.lead_max_dist_m)
        & (near["lateral_m"].abs() < sc.lane_half_width_m)
        & (near["heading_diff_rad"] < np.deg2rad(sc.lead_max_heading_deg))
    ]
    ahead = ahead[ego.governed[ahead["frame"].to_numpy(np.int64)]]
    ahead = ahead.sort_values(["frame", "along_m"], ignore_index=True)
    stopped_rows = _queue_front_rows(ahead, ego)
    lead = ahead.drop_duplicates("frame")
    f = lead["frame"].to_numpy(np.int64)
    front = ego.stop_dist_m[f] - (lead["along_m"] + lead["length_m"] / 2.0).to_numpy()
    vid = lead["track_id"].to_numpy(np.int64)

    row = lead["row"].to_numpy(np.int64)
    key = full["key"].to_numpy(np.int64)
    s_m = full["s_m"].to_numpy(np.float64)
    stands = np.r_[0, np.cumsum(full["stand"].to_numpy(bool))]
    end = row_at_or_before(key, key[row] + frames_for(sc.lookahead_s, period_s))
    speed = lead["speed_mps"].to_numpy(np.float64)
    proceeds = (
        (speed >= sc.go_speed_mps)
        & (front + lead["length_m"].to_numpy() > 0.0)  # its rear has not crossed yet
        & (s_m[end] - s_m[row] >= front)
        & (stands[end + 1] - stands[row] == 0)
    )
    proceed_rows = _rows(f[proceeds], vid[proceeds], _cm_array(speed[proceeds]))
    return stopped_rows, proceed_rows


def _queue_front_rows(ahead: pd.DataFrame, ego: _Ego) -> list[Row]:
    """lead_stopped rows: the front vehicle of the standing queue ahead of the ego, per frame.

    The queue is the run of standing vehicles ahead in the ego's lane, nearest first, each
    within QUEUE_GAP_M of the one behind it; the paper's rule looks at the first vehicle of
    the lane, which is the one the light holds (the ego's direct lead may stand 20 m back).
    `ahead` is sorted by frame, then distance ahead.
    """
    if ahead.empty:
        return []
    frame = ahead["frame"].to_numpy(np.int64)
    along = ahead["along_m"].to_numpy(np.float64)
    half = ahead["length_m"].to_numpy(np.float64) / 2.0
    standing = ahead["stands_ahead"].to_numpy(bool)
    first = np.r_[True, frame[1:] != frame[:-1]]
    # the free space to the vehicle behind (the ego's front for the nearest one)
    prev_front = np.r_[0.0, along[:-1] + half[:-1]]
    gap = np.where(first, along - half, along - half - prev_front)
    ok = standing & (gap <= QUEUE_GAP_M)
    # a vehicle is in the queue while every vehicle before it in its frame is
    broken = np.cumsum(~ok)
    start = np.maximum.accumulate(np.where(first, np.arange(len(frame)), 0))
    before = np.where(start > 0, broken[start - 1], 0)
    in_queue = broken - before == 0
    # the queue is a prefix of each frame's rows: its front is its last row
    next_in_queue = np.r_[(frame[1:] == frame[:-1]) & in_queue[1:], False]
    front_rows = np.flatnonzero(in_queue & ~next_in_queue)
    f = frame[front_rows]
    front = ego.stop_dist_m[f] - (along[front_rows] + half[front_rows])
    vid = ahead["track_id"].to_numpy(np.int64)[front_rows]
    return _rows(f, vid, _cm_array(front))


def _blockers(near: pd.DataFrame, ego: _Ego, sc: SignalConfig) -> list[Row]:
    f = near["frame"].to_numpy(np.int64)
    governed = ego.governed[f]
    limit = np.where(governed, ego.stop_dist_m[f] + sc.blocker_past_line_m, sc.lead_max_dist_m)
    in_path = (
        (near["along_m"].to_numpy() > 0.0)
        & (near["along_m"].to_numpy() <= limit)
        & (near["lateral_m"].abs().to_numpy() < sc.lane_half_width_m + near["width_m"] / 2.0)
    )
    non_vehicle = near["classification"].isin(BLOCKER_CLASSES).to_numpy()
    stuck_across = (
        near["classification"].isin(VEHICLE_CLASSES).to_numpy()
        & near["stand"].to_numpy(bool)
        & (near["heading_diff_rad"].to_numpy() >= np.deg2rad(sc.lead_max_heading_deg))
    )
    pick = in_path & (non_vehicle | stuck_across)
    hit = near[pick]
    dist = np.maximum(hit["along_m"] - hit["length_m"] / 2.0, 0.0).to_numpy()
    return _rows(
        hit["frame"].to_numpy(np.int64), hit["track_id"].to_numpy(np.int64), _cm_array(dist)
    )


def _junction_blocked(
    near: pd.DataFrame, ego: _Ego, tables: LogTables, sc: SignalConfig, selected: np.ndarray
) -> list[Row]:
    """(F, V): road user V stands inside the junction the ego waits at, ahead of the ego in its
    corridor: the way through is blocked, whatever the light shows (a driver does not enter a
    junction it cannot leave). Inside means its box centre lies in the junction polygon."""
    f = near["frame"].to_numpy(np.int64)
    ahead = ego.junction_ahead[f]
    candidate = (
        ego.governed[f]
        & (ahead != NO_JUNCTION)
        & near["stand"].to_numpy(bool)
        & (near["along_m"].to_numpy() > 0.0)
        & (near["lateral_m"].abs().to_numpy() < sc.lane_half_width_m + near["width_m"] / 2.0)
    )
    inside = np.zeros(len(near), dtype=bool)
    x, y = near["x_m"].to_numpy(np.float64), near["y_m"].to_numpy(np.float64)
    for jid, polygon in zip(tables.junctions["junction_id"], tables.junctions["polygon"]):
        idx = np.flatnonzero(candidate & (ahead == int(jid)))
        if len(idx):
            inside[idx] = distance_to_polygon_m(x[idx], y[idx], polygon) == 0.0
    hit = near[inside]
    rows = set(_rows(hit["frame"].to_numpy(np.int64), hit["track_id"].to_numpy(np.int64)))
    # a detection dropped for a moment (a tracker's gap, up to track_gap_s) has not moved on
    gap = frames_for(sc.track_gap_s, frame_period_s(tables))
    by_track: dict[int, list[int]] = {}
    for f_, v in sorted(rows):
        by_track.setdefault(int(v), []).append(int(f_))
    for v, seen in by_track.items():
        for a, b in itertools.pairwise(seen):
            if 1 < b - a <= gap + 1:
                rows.update((f_, v) for f_ in range(a + 1, b) if selected[f_])
    return sorted(rows)


def _cross_moving(near: pd.DataFrame, ego: _Ego, tables: LogTables, sc: SignalConfig) -> list[Row]:
    f = near["frame"].to_numpy(np.int64)
    ahead = ego.junction_ahead[f]
    candidate = (
        (ahead != NO_JUNCTION)
        & near["classification"].isin(VEHICLE_CLASSES).to_numpy()
        & (near["speed_mps"].to_numpy() >= sc.go_speed_mps)
        & (
            crossing_angle_rad(near["yaw_rad"].to_numpy(), ego.yaw_rad[f])
            > np.deg2rad(sc.cross_min_angle_deg)
        )
    )
    inside = np.zeros(len(near), dtype=bool)
    x, y = near["x_m"].to_numpy(np.float64), near["y_m"].to_numpy(np.float64)
    for jid, polygon in zip(tables.junctions["junction_id"], tables.junctions["polygon"]):
        idx = np.flatnonzero(candidate & (ahead == int(jid)))
        if len(idx):
            inside[idx] = distance_to_polygon_m(x[idx], y[idx], polygon) <= sc.junction_near_m
    hit = near[inside]
    return _rows(
        hit["frame"].to_numpy(np.int64),
        hit["track_id"].to_numpy(np.int64),
        _cm_array(hit["speed_mps"].to_numpy()),
    )


# --- clusters --------------------------------------------------------------------------------


def _cross_flow(
    clusters: pd.DataFrame, ego: _Ego, sc: SignalConfig, selected: np.ndarray
) -> list[Row]:
    out: list[Row] = []
    through = clusters[clusters["behaviour"].isin(THROUGH_JUNCTION) & ~clusters["ego_member"]]
    for _, cluster in through.iterrows():
        f = _cluster_frames(cluster, selected)
        across = crossing_angle_rad(np.full(len(f), cluster["heading_rad"]), ego.yaw_rad[f])
        f = f[
            (ego.junction_ahead[f] == cluster["junction_id"])
            & (across > np.deg2rad(sc.cross_min_angle_deg))
        ]
        out += [(int(x), int(cluster["cluster_id"]), int(cluster["members"])) for x in f]
    return out


# --- claims ----------------------------------------------------------------------------------


def _claim_light(tables: LogTables, selected: np.ndarray) -> list[Row]:
    out: list[Row] = []
    for source, claims in tables.light_claims.items():
        if claims.empty:
            continue
        check_columns(claims, LIGHT_CLAIM_COLUMNS, f"{tables.path}: light claims {source}")
        f = claims["frame"].to_numpy(np.int64)
        ok = claims["has_light"].to_numpy(bool) & (f >= 0) & (f < len(selected))
        ok[ok] = selected[f[ok]]
        states = claims["state"].astype(str).to_numpy()[ok]
        out += [(int(fr), str(source), str(s)) for fr, s in zip(f[ok], states)]
    return out


def _claim_light_soon(tables: LogTables, selected: np.ndarray, ahead: int, hold: int) -> list[Row]:
    """(F, S, State): within `ahead` frames after F the claim of S changes to State, and
    keeps it for at least `hold` frames; F's own claim is steady (it lasts `hold` frames, or is
    the first since the ego came into the light's reach), except before a yellow."""
    n = len(selected)
    out: set[Row] = set()
    for source, claims in tables.light_claims.items():
        if claims.empty:
            continue
        state = np.full(n, "", dtype=object)
        f = claims["frame"].to_numpy(np.int64)
        ok = claims["has_light"].to_numpy(bool) & (f >= 0) & (f < n)
        state[f[ok]] = claims["state"].astype(str).to_numpy()[ok]
        # a turning light holds its new state; a flickering claim (a noisy model) does not
        run = np.cumsum(np.r_[True, state[1:] != state[:-1]])
        run_end = np.flatnonzero(np.r_[run[1:] != run[:-1], True])
        run_len = run_end[run - 1] - np.arange(n) + 1
        run_start = np.flatnonzero(np.r_[True, run[1:] != run[:-1]])
        # F's own claim is no flicker: it lasts, or it is the first claim since the ego
        # entered the light's reach (how long the light showed it before, no one can tell)
        starts = run_start[run - 1]
        fresh = (starts == 0) | (state[np.maximum(starts - 1, 0)] == "")
        steady = (run_end[run - 1] - starts + 1 >= hold) | fresh
        # a look-ahead past the log's end finds no later claim: the loop ends with the log
        for d in range(1, min(ahead, n) + 1):
            pad = min(d, n)  # a log shorter than `ahead` frames: no frame has a later one
            later = np.r_[state[d:], np.full(pad, "", dtype=object)]
            lasting = np.r_[run_len[d:], np.zeros(pad, dtype=np.int64)] >= hold
            change = selected & (state != "") & (later != "") & (later != state) & lasting
            # a lasting yellow is the light changing, whatever the claim showed just before it
            # (a green cut short by a wrong red is still the green that turns yellow)
            change &= steady | (later == LightState.YELLOW.value)
            out.update(
                (int(fr), str(source), str(st))
                for fr, st in zip(np.flatnonzero(change), later[change])
            )
    return sorted(out)


# --- helpers ---------------------------------------------------------------------------------


def _cm(value_m: float) -> int:
    return round(float(value_m) * 100.0)


def _cm_array(values_m: np.ndarray | pd.Series) -> np.ndarray:
    return np.rint(np.asarray(values_m, dtype=np.float64) * 100.0).astype(np.int64)


def _rows(*columns: np.ndarray) -> list[Row]:
    """Tuples of plain Python ints from equal-length integer arrays."""
    return list(zip(*(np.asarray(c, dtype=np.int64).tolist() for c in columns)))
