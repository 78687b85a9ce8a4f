"""Behaviour events of every vehicle (the ego included) from its whole, known trajectory.

Each row of a track gets one behaviour, by precedence:

1. inside a junction polygon: TURN_LEFT / TURN_RIGHT / STRAIGHT from the heading change
   between the row before the traversal and the row after it (`turn_min_angle_deg`);
2. standing for at least `lookahead_s`: STOP;
3. shifting sideways by `lane_change_min_m` (about a lane) within `lane_change_window_s`,
   outside junctions, with little heading change: CHANGE_LANE_LEFT / CHANGE_LANE_RIGHT;
4. otherwise LANE_FOLLOW.

Consecutive rows of one behaviour form an event. The sideways shift is measured against the
mean of the start and end headings: on a circular arc the chord runs along exactly that mean,
so a curve shows no shift while a lane change on a straight or curved road shows its full one.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from audit.config import SignalConfig
from audit.ingest.tables import LogTables
from audit.signals.geometry import NO_JUNCTION, to_local, wrap_rad
from audit.signals.tracks import (
    EGO_TRACK_ID,
    build_tracks,
    frame_period_s,
    frames_for,
    row_at_or_before,
)
from datalog.vocab import Behaviour

# Column order of the events table (one row per behaviour event of one track).
EVENT_COLUMNS: tuple[str, ...] = (
    "event_id",  # int64, 0.. in order of start_ns, track_id
    "track_id",  # int64; the ego is EGO_TRACK_ID (-1)
    "is_ego",  # bool
    "behaviour",  # str, a datalog.vocab.Behaviour value
    "first_frame",  # int64
    "last_frame",  # int64
    "start_ns",  # int64
    "end_ns",  # int64
    "start_x_m",  # float64, where the behaviour starts (what DBSCAN clusters)
    "start_y_m",
    "end_x_m",
    "end_y_m",
    "start_yaw_rad",  # heading before the event (the row before it, if the track has one)
    "end_yaw_rad",  # heading after the event
    "heading_change_rad",  # end_yaw - start_yaw wrapped to [-pi, pi); positive: left
    "lateral_offset_m",  # sideways shift start -> end against the mean heading; positive: left
    "junction_id",  # int64, the junction traversed (turn/straight events), else -1
    "mean_speed_mps",  # float64
)

_CODES: tuple[Behaviour, ...] = tuple(Behaviour)
_CODE = {b: i for i, b in enumerate(_CODES)}


def empty_events() -> pd.DataFrame:
    return pd.DataFrame({c: pd.Series(dtype=_dtype(c)) for c in EVENT_COLUMNS})


def build_events(tables: LogTables, cfg: SignalConfig) -> pd.DataFrame:
    """Behaviour events of the ego and every vehicle of `tables.objects` (EVENT_COLUMNS)."""
    tracks = build_tracks(tables, cfg, vehicles_only=True)
    if tracks.empty:
        return empty_events()
    period_s = frame_period_s(tables)
    code = np.full(len(tracks), _CODE[Behaviour.LANE_FOLLOW], dtype=np.int64)
    _mark_lane_changes(tracks, cfg, period_s, code)
    code[_stop_rows(tracks)] = _CODE[Behaviour.STOP]
    in_junction, junction_code = _junction_codes(tracks, cfg)
    code[in_junction] = junction_code[in_junction]
    return _events_from_codes(tracks, code)


def _stop_rows(tracks: pd.DataFrame) -> np.ndarray:
    """Rows of stand runs that last the look-ahead (a run qualifies if it starts one)."""
    stand = tracks["stand"].to_numpy(bool)
    segment = tracks["segment"].to_numpy(np.int64)
    run = _run_ids(stand, segment)
    qualifies = np.bincount(run, weights=tracks["stands_ahead"].to_numpy(bool)) > 0
    out: np.ndarray = stand & qualifies[run]
    return out


def _junction_codes(tracks: pd.DataFrame, cfg: SignalConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per row: inside a junction, and the turn/straight code of its traversal."""
    jid = tracks["junction_id"].to_numpy(np.int64)
    segment = tracks["segment"].to_numpy(np.int64)
    yaw = tracks["yaw_rad"].to_numpy(np.float64)
    run = _run_ids(jid, segment)
    first, last = _run_bounds(run)
    before, after = _outer_rows(first, last, segment)
    turn = wrap_rad(yaw[after] - yaw[before])
    limit = np.deg2rad(cfg.turn_min_angle_deg)
    run_code = np.where(
        turn > limit,
        _CODE[Behaviour.TURN_LEFT],
        np.where(turn < -limit, _CODE[Behaviour.TURN_RIGHT], _CODE[Behaviour.STRAIGHT]),
    )
    return jid != NO_JUNCTION, run_code[run]


def _mark_lane_changes(
    tracks: pd.DataFrame, cfg: SignalConfig, period_s: float, code: np.ndarray
) -> None:
    """Label the rows of every lane change (see the module doc) in `code`, in place."""
    key = tracks["key"].to_numpy(np.int64)
    segment = tracks["segment"].to_numpy(np.int64)
    x = tracks["x_m"].to_numpy(np.float64)
    y = tracks["y_m"].to_numpy(np.float64)
    yaw = tracks["yaw_rad"].to_numpy(np.float64)
    s_m = tracks["s_m"].to_numpy(np.float64)
    rows = np.arange(len(key))
    end = row_at_or_before(key, key + frames_for(cfg.lane_change_window_s, period_s))
    # a window reaching into a junction stops before it: lane changes end at junctions
    in_junction = tracks["junction_id"].to_numpy(np.int64) != NO_JUNCTION
    junction_idx = np.flatnonzero(in_junction)
    nxt = np.searchsorted(junction_idx, rows)
    has_next = nxt < len(junction_idx)
    padded = np.r_[junction_idx, len(rows)]  # a sentinel keeps the look-up in bounds
    next_row = np.where(has_next, padded[nxt], rows)
    cut = has_next & (segment[next_row] == segment) & (next_row <= end)
    end = np.where(cut, next_row - 1, end)
    turn = wrap_rad(yaw[end] - yaw)
    _, lateral = to_local(x[end] - x, y[end] - y, yaw + turn / 2.0)
    candidate = (
        (end > rows)
        & (np.abs(turn) < np.deg2rad(cfg.lane_change_max_heading_deg))
        & (s_m[end] - s_m >= cfg.lane_change_min_travel_m)
        & (np.abs(lateral) >= cfg.lane_change_min_m)
        & ~in_junction
    )
    direction = np.where(candidate, np.sign(lateral), 0.0).astype(np.int64)
    run = _run_ids(direction, segment)
    first, last = _run_bounds(run)
    # a window starting at the run's last row still holds the whole shift: the change starts
    # there; windows from the run's first row end where the shift is complete
    span_lo = np.minimum(last, end[first])
    span_hi = np.maximum(last, end[first])
    run_dir = direction[first]
    for sign, behaviour in ((1, Behaviour.CHANGE_LANE_LEFT), (-1, Behaviour.CHANGE_LANE_RIGHT)):
        pick = run_dir == sign
        cover = np.zeros(len(key) + 1, dtype=np.int64)
        np.add.at(cover, span_lo[pick], 1)
        np.add.at(cover, span_hi[pick] + 1, -1)
        code[np.cumsum(cover)[:-1] > 0] = _CODE[behaviour]


def _events_from_codes(tracks: pd.DataFrame, code: np.ndarray) -> pd.DataFrame:
    segment = tracks["segment"].to_numpy(np.int64)
    jid = tracks["junction_id"].to_numpy(np.int64)
    run = _run_ids(code * (int(jid.max(initial=0)) + 2) + (jid + 1), segment)
    first, last = _run_bounds(run)
    x = tracks["x_m"].to_numpy(np.float64)
    y = tracks["y_m"].to_numpy(np.float64)
    yaw = tracks["yaw_rad"].to_numpy(np.float64)
    speed = tracks["speed_mps"].to_numpy(np.float64)
    frame = tracks["frame"].to_numpy(np.int64)
    stamp = tracks["stamp_ns"].to_numpy(np.int64)
    tid = tracks["track_id"].to_numpy(np.int64)
    before, after = _outer_rows(first, last, segment)
    turn = wrap_rad(yaw[after] - yaw[before])
    # the shift against the rows' own mean heading (a neighbour's heading may be mid-change)
    own_turn = wrap_rad(yaw[last] - yaw[first])
    _, lateral = to_local(x[last] - x[first], y[last] - y[first], yaw[first] + own_turn / 2.0)
    counts = last - first + 1
    events = pd.DataFrame(
        {
            "track_id": tid[first],
            "is_ego": tid[first] == EGO_TRACK_ID,
            "behaviour": [_CODES[c].value for c in code[first]],
            "first_frame": frame[first],
            "last_frame": frame[last],
            "start_ns": stamp[first],
            "end_ns": stamp[last],
            "start_x_m": x[first],
            "start_y_m": y[first],
            "end_x_m": x[last],
            "end_y_m": y[last],
            "start_yaw_rad": yaw[before],
            "end_yaw_rad": yaw[after],
            "heading_change_rad": turn,
            "lateral_offset_m": lateral,
            "junction_id": jid[first],
            "mean_speed_mps": np.add.reduceat(speed, first) / counts,
        }
    )
    events = events.sort_values(["start_ns", "track_id"], kind="stable", ignore_index=True)
    events.insert(0, "event_id", np.arange(len(events), dtype=np.int64))
    return events.astype({c: _dtype(c) for c in EVENT_COLUMNS})


def _run_ids(values: np.ndarray, segment: np.ndarray) -> np.ndarray:
    """0-based id of each run of equal values inside a segment (rows contiguous)."""
    if len(values) == 0:
        return np.zeros(0, dtype=np.int64)
    new = np.ones(len(values), dtype=bool)
    new[1:] = (values[1:] != values[:-1]) | (segment[1:] != segment[:-1])
    return np.cumsum(new) - 1


def _outer_rows(
    first: np.ndarray, last: np.ndarray, segment: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The row before each run and the row after it, where the segment has one (else the
    run's own first / last row)."""
    before = np.where(
        (first > 0) & (segment[np.maximum(first - 1, 0)] == segment[first]), first - 1, first
    )
    nxt = np.minimum(last + 1, len(segment) - 1)
    after = np.where((last + 1 < len(segment)) & (segment[nxt] == segment[last]), nxt, last)
    return before, after


def _run_bounds(run: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and last row index of each run id 0..max."""
    starts = np.flatnonzero(np.r_[True, run[1:] != run[:-1]]) if len(run) else run
    ends = np.r_[starts[1:] - 1, len(run) - 1] if len(run) else run
    return starts.astype(np.int64), ends.astype(np.int64)


def _dtype(column: str) -> str:
    if column == "behaviour":
        return "str"
    if column == "is_ego":
        return "bool"
    if column.endswith(("_m", "_rad", "_mps")):
        return "float64"
    return "int64"
