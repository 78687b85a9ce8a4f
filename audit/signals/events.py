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

Lane changes are found on smoothed tracks (`smoothed_poses`: a Gaussian of `track_smooth_s`
over each segment's x, y and heading, in pieces split at junctions; tracker jitter of a few
decimetres and degrees would otherwise add up to a lane's width over the window) and with
hysteresis: the track is seen keeping to a line (within `lane_keep_tolerance_m`, with a steady
heading, outside junctions) for `lane_change_hold_s` before the change and after it, and the
shift of at least `lane_change_min_m` still holds over that time after the window. The shift
is measured against the headings averaged over those two spans, both against the line before
and against the chord of a curve, and the smaller counts. Two opposite changes less than the
hold time apart are one change and the echo of its tilted heading: the weaker is dropped.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.ndimage import gaussian_filter1d

from audit.config import SignalConfig
from audit.ingest.tables import LogTables
from audit.signals.geometry import NO_JUNCTION, to_local, wrap_rad
from audit.signals.tracks import (
    EGO_TRACK_ID,
    build_tracks,
    frame_period_s,
    frames_for,
    row_at_or_before,
    segment_cumsum,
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


def smoothed_poses(
    tracks: pd.DataFrame, cfg: SignalConfig, period_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, y and heading of every row, smoothed per segment (a Gaussian of `track_smooth_s`).

    The heading is smoothed as its unit vector (no jump at +-pi). A segment is smoothed in
    pieces split where it enters or leaves a junction: a turn is no jitter, and smoothed into
    the road beyond it would bend the first metres after the junction. A piece shorter than
    the filter's kernel is left as it is: too short to tell jitter from motion.
    """
    x = tracks["x_m"].to_numpy(np.float64)
    y = tracks["y_m"].to_numpy(np.float64)
    yaw = tracks["yaw_rad"].to_numpy(np.float64)
    sigma = cfg.track_smooth_s / period_s
    if sigma <= 0 or len(x) == 0:
        return x, y, yaw
    radius = int(4.0 * sigma + 0.5)  # gaussian_filter1d's own kernel radius (truncate=4)
    poses = np.stack([x, y, np.cos(yaw), np.sin(yaw)])
    smooth = poses.copy()
    piece = _run_ids(tracks["junction_id"].to_numpy(np.int64), tracks["segment"].to_numpy(np.int64))
    starts = np.flatnonzero(np.r_[True, piece[1:] != piece[:-1]])
    ends = np.r_[starts[1:], len(piece)]
    for lo, hi in zip(starts.tolist(), ends.tolist()):
        if hi - lo > 2 * radius:
            smooth[:, lo:hi] = gaussian_filter1d(poses[:, lo:hi], sigma, axis=1, mode="nearest")
    return smooth[0], smooth[1], np.arctan2(smooth[3], smooth[2])


def _mark_lane_changes(
    tracks: pd.DataFrame, cfg: SignalConfig, period_s: float, code: np.ndarray
) -> None:
    """Label the rows of every lane change (see the module doc) in `code`, in place."""
    key = tracks["key"].to_numpy(np.int64)
    segment = tracks["segment"].to_numpy(np.int64)
    x, y, yaw = smoothed_poses(tracks, cfg, period_s)
    step = np.hypot(np.diff(x, prepend=x[:1]), np.diff(y, prepend=y[:1]))
    step[np.r_[True, segment[1:] != segment[:-1]]] = 0.0
    s_m = segment_cumsum(step, segment)
    rows = np.arange(len(key))
    window = frames_for(cfg.lane_change_window_s, period_s)
    end = row_at_or_before(key, key + window)
    # a window reaching into a junction stops before it: lane changes end at junctions
    in_junction = tracks["junction_id"].to_numpy(np.int64) != NO_JUNCTION
    junction_idx = np.flatnonzero(in_junction)
    nxt = np.searchsorted(junction_idx, rows)
    has_next = nxt < len(junction_idx)
    padded = np.r_[junction_idx, len(rows)]  # a sentinel keeps the look-up in bounds
    next_row = np.where(has_next, padded[nxt], rows)
    limit = np.where(has_next & (segment[next_row] == segment), next_row - 1, len(rows) - 1)
    end = np.minimum(end, limit)
    hold = frames_for(cfg.lane_change_hold_s, period_s)
    starts = np.flatnonzero(np.r_[True, segment[1:] != segment[:-1]])
    counts = np.diff(np.r_[starts, len(key)])
    first_row = np.repeat(starts, counts)
    last_row = np.repeat(np.r_[starts[1:], len(key)] - 1, counts)
    stop = np.minimum(limit, last_row)
    # the window ends early enough that the hold after it is seen before the track ends
    # (track lost, log over): the new offset must be seen to hold. Before a junction what is
    # seen of it counts: lane changes end at junctions, often just before them
    at_junction = limit < last_row
    end = np.where(
        at_junction, end, np.minimum(end, np.searchsorted(key, key[stop] - hold, side="left"))
    )
    post_hi = np.maximum(np.minimum(row_at_or_before(key, key[end] + hold), stop), end)
    pre_lo = np.searchsorted(key, key - hold, side="left")  # stays inside the segment
    # the line before must be seen too, and on the road: the end of a turn is no line
    junction_rows = np.r_[0, np.cumsum(in_junction)]
    seen_before = (key[first_row] <= key - hold) & (
        junction_rows[rows + 1] - junction_rows[pre_lo] == 0
    )
    # the reference: the track's own heading averaged over the hold time before the start
    # (the line it held) and after the end (the line it settles on), so that a tracker's
    # heading jitter averages out; their mean is the chord of a curve (no shift on a curve)
    cos_sum = np.r_[0.0, np.cumsum(np.cos(yaw))]
    sin_sum = np.r_[0.0, np.cumsum(np.sin(yaw))]
    before = np.arctan2(sin_sum[rows + 1] - sin_sum[pre_lo], cos_sum[rows + 1] - cos_sum[pre_lo])
    post = np.arctan2(sin_sum[post_hi + 1] - sin_sum[end], cos_sum[post_hi + 1] - cos_sum[end])
    turn = wrap_rad(post - before)
    reference = before + turn / 2.0
    # a line is held with a steady heading: over the hold time it turns no faster than the
    # window's curve limit allows (the end of a turn just past a junction does)
    steady = np.deg2rad(cfg.lane_change_max_heading_deg) * hold / window
    steady_before = np.abs(wrap_rad(yaw[rows] - yaw[pre_lo])) <= steady
    steady_after = np.abs(wrap_rad(yaw[post_hi] - yaw[end])) <= steady

    def shift(to: np.ndarray) -> np.ndarray:
        # the smaller of the shifts against the line held before and against the chord of
        # a curve (zero where they disagree in sign): a curve shifts only against the first,
        # and a window whose end heading a change still tilts only against the second
        _, on_line = to_local(x[to] - x, y[to] - y, before)
        _, on_chord = to_local(x[to] - x, y[to] - y, reference)
        agree = np.sign(on_line) == np.sign(on_chord)
        out: np.ndarray = np.where(
            agree, np.sign(on_chord) * np.minimum(np.abs(on_line), np.abs(on_chord)), 0.0
        )
        return out

    lateral = shift(end)
    sign = np.sign(lateral)
    candidate = (
        (end > rows)
        & (np.abs(turn) < np.deg2rad(cfg.lane_change_max_heading_deg))
        & (s_m[end] - s_m >= cfg.lane_change_min_travel_m)
        & (np.abs(lateral) >= cfg.lane_change_min_m)
        & ~in_junction
        & seen_before
        & steady_before
        & steady_after
    )
    frame = tracks["frame"].to_numpy(np.int64)
    # a hold longer than the log reaches past every track's end: the loop ends with the log
    span = int(frame.max() - frame.min()) + 1 if len(frame) else 0
    for j in range(1, min(hold, span) + 1):
        # hysteresis: the new offset holds (past a junction: what is seen before it) ...
        later = np.minimum(row_at_or_before(key, key[end] + j), post_hi)
        candidate &= sign * shift(later) >= cfg.lane_change_min_m
        # ... and the track kept to a line over the hold time before the start and after the
        # end (a chord across a lane change would tilt the reference and invent a shift)
        earlier = np.maximum(row_at_or_before(key, key - j), pre_lo)
        _, off_before = to_local(x[earlier] - x[pre_lo], y[earlier] - y[pre_lo], before)
        _, off_after = to_local(x[later] - x[end], y[later] - y[end], post)
        candidate &= np.abs(off_before) < cfg.lane_keep_tolerance_m
        candidate &= np.abs(off_after) < cfg.lane_keep_tolerance_m
    direction = np.where(candidate, sign, 0.0).astype(np.int64)
    run = _run_ids(direction, segment)
    first, last = _run_bounds(run)
    # a window starting at the run's last row still holds the whole shift: the change starts
    # there; windows from the run's first row end where the shift is complete
    span_lo = np.minimum(last, end[first])
    span_hi = np.maximum(last, end[first])
    run_dir = _without_reversals(
        direction[first],
        np.maximum.reduceat(np.abs(lateral), first) if len(first) else first,
        span_lo,
        span_hi,
        key,
        segment,
        hold,
    )
    for sign_, behaviour in ((1, Behaviour.CHANGE_LANE_LEFT), (-1, Behaviour.CHANGE_LANE_RIGHT)):
        pick = run_dir == sign_
        cover = np.zeros(len(key) + 1, dtype=np.int64)
        np.add.at(cover, span_lo[pick], 1)
        np.add.at(cover, span_hi[pick] + 1, -1)
        code[np.cumsum(cover)[:-1] > 0] = _CODE[behaviour]


def _without_reversals(
    run_dir: np.ndarray,
    strength: np.ndarray,
    span_lo: np.ndarray,
    span_hi: np.ndarray,
    key: np.ndarray,
    segment: np.ndarray,
    hold: int,
) -> np.ndarray:
    """Run directions with the weaker of two opposite lane changes less than the hold time
    apart set to 0: no vehicle settles in a lane in less (a window whose reference the real
    change tilts shows a shift the other way just before or after it)."""
    out = run_dir.copy()
    idx = np.flatnonzero(run_dir != 0)
    if len(idx) < 2:
        return out
    a, b = idx[:-1], idx[1:]
    close = (
        (segment[span_lo[a]] == segment[span_lo[b]])
        & (run_dir[a] != run_dir[b])
        & (key[span_lo[b]] - key[span_hi[a]] < hold)
    )
    weaker = np.where(strength[a] < strength[b], a, b)
    out[weaker[close]] = 0
    return out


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
    out: np.ndarray = np.cumsum(new) - 1
    return out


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
