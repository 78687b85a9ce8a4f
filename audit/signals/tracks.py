"""One table of every track (the ego included) with the per-row quantities events and facts share.

Rows are sorted by (segment, frame). A segment is one stretch of a track without a gap longer
than `SignalConfig.track_gap_s`; every look-ahead stays inside its segment. The ego is the
track `EGO_TRACK_ID` (-1) whatever `LogTables.ego_id` says, so rules can name it.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.ndimage import median_filter

from audit.config import SignalConfig
from audit.errors import IngestError
from audit.ingest.tables import EGO_COLUMNS, OBJECT_COLUMNS, LogTables
from audit.signals.geometry import junction_of_points

EGO_TRACK_ID = -1
KEY_PADDING_FRAMES = 100_000
# derived_object_msgs classifications that are vehicles (BIKE, CAR, TRUCK, MOTORCYCLE, OTHER)
VEHICLE_CLASSES = frozenset({5, 6, 7, 8, 9})
# non-vehicle road users and obstacles: UNKNOWN*, PEDESTRIAN, BARRIER
BLOCKER_CLASSES = frozenset({0, 1, 2, 3, 4, 10})
EGO_CLASS = 6
EGO_LENGTH_M = 4.5
EGO_WIDTH_M = 1.9

TRACK_COLUMNS = (
    "frame",
    "stamp_ns",
    "track_id",
    "classification",
    "x_m",
    "y_m",
    "yaw_rad",
    "speed_mps",
    "length_m",
    "width_m",
    "segment",  # int64, one per gap-free stretch of a track
    "key",  # int64, segment * stride + frame: sorted, for look-ups by frame inside a segment
    "junction_id",  # int64, junction polygon the row lies in, -1 none
    "stand",  # bool, speed below stop_speed_mps
    "stands_ahead",  # bool, stands at every row over the next lookahead_s
    "s_m",  # float64, arc length travelled since the start of the segment
)


def frame_period_s(tables: LogTables) -> float:
    """The median period of the ego clock (0.1 s when the log is too short to tell)."""
    stamps = tables.stamps_ns
    if len(stamps) < 2:
        return 0.1
    period = float(np.median(np.diff(stamps))) / 1e9
    return period if period > 0 else 0.1


def frames_for(seconds: float, period_s: float) -> int:
    """A duration in whole frames, at least 1."""
    return max(1, round(seconds / period_s))


def check_columns(table: pd.DataFrame, layout: dict[str, str], what: str) -> None:
    missing = [c for c in layout if c not in table.columns]
    if missing:
        raise IngestError(f"{what}: table lacks columns {', '.join(missing)}")


def ego_track(tables: LogTables) -> pd.DataFrame:
    """The ego odometry as a track in OBJECT_COLUMNS layout."""
    check_columns(tables.ego, EGO_COLUMNS, f"{tables.path}: ego odometry")
    ego = tables.ego[list(EGO_COLUMNS)].copy()
    ego["track_id"] = EGO_TRACK_ID
    ego["classification"] = EGO_CLASS
    ego["length_m"] = EGO_LENGTH_M
    ego["width_m"] = EGO_WIDTH_M
    return ego[list(OBJECT_COLUMNS)]


def build_tracks(tables: LogTables, cfg: SignalConfig, *, vehicles_only: bool) -> pd.DataFrame:
    """Ego plus road users (only vehicle classes when vehicles_only) with TRACK_COLUMNS."""
    check_columns(tables.objects, OBJECT_COLUMNS, f"{tables.path}: road users")
    objects = tables.objects[list(OBJECT_COLUMNS)]
    if tables.ego_id is not None:
        # ingest drops the ego already; a recorder that repeats it must not make a twin
        objects = objects[objects["track_id"] != tables.ego_id]
    if vehicles_only:
        objects = objects[objects["classification"].isin(VEHICLE_CLASSES)]
    parts = [ego_track(tables), objects]
    tracks = pd.concat([p for p in parts if len(p)], ignore_index=True)
    if tracks.empty:
        tracks = ego_track(tables)
    tracks = tracks.sort_values(["track_id", "frame"], kind="stable", ignore_index=True)
    return annotate_tracks(tracks, tables, cfg)


def annotate_tracks(tracks: pd.DataFrame, tables: LogTables, cfg: SignalConfig) -> pd.DataFrame:
    """Add segment, key, junction_id, stand, stands_ahead and s_m to tracks sorted by id, frame."""
    period_s = frame_period_s(tables)
    tid = tracks["track_id"].to_numpy(np.int64)
    frame = tracks["frame"].to_numpy(np.int64)
    gap = frames_for(cfg.track_gap_s, period_s)
    new_segment = np.ones(len(tracks), dtype=bool)
    new_segment[1:] = (tid[1:] != tid[:-1]) | (np.diff(frame) > gap)
    segment = np.cumsum(new_segment) - 1
    # the padding keeps every look-ahead (key + a few seconds of frames) inside its segment
    stride = int(max(frame.max(initial=0), tables.n_frames)) + 1 + KEY_PADDING_FRAMES
    key = segment * stride + frame
    x = tracks["x_m"].to_numpy(np.float64)
    y = tracks["y_m"].to_numpy(np.float64)
    step = np.hypot(np.diff(x, prepend=x[:1]), np.diff(y, prepend=y[:1]))
    step[new_segment] = 0.0
    speed = tracks["speed_mps"].to_numpy(np.float64)
    smoothed = median_speed(speed, segment, frames_for(cfg.stand_median_s, period_s))
    stand = np.where(tid == EGO_TRACK_ID, speed, smoothed) < cfg.stop_speed_mps
    out = tracks.copy()
    out["segment"] = segment.astype(np.int64)
    out["key"] = key.astype(np.int64)
    out["junction_id"] = junction_of_points(x, y, tables.junctions)
    out["stand"] = stand
    out["stands_ahead"] = stands_over(key, stand, frames_for(cfg.lookahead_s, period_s))
    out["s_m"] = segment_cumsum(step, segment)
    return out


def median_speed(speed_mps: np.ndarray, segment: np.ndarray, window: int) -> np.ndarray:
    """Centred running median of each row's speed over `window` rows of its own segment
    (scipy's median_filter); rows whose window would leave the segment keep their speed."""
    half = window // 2
    if half < 1 or 2 * half + 1 > len(speed_mps):  # no row's window fits: every row keeps its own
        return speed_mps
    med = median_filter(speed_mps, size=2 * half + 1, mode="nearest")
    idx = np.arange(len(speed_mps))
    lo = segment[np.maximum(idx - half, 0)]
    hi = segment[np.minimum(idx + half, len(idx) - 1)]
    inside = (lo == segment) & (hi == segment) & (idx >= half) & (idx + half < len(idx))
    out: np.ndarray = np.where(inside, med, speed_mps)
    return out


def segment_cumsum(values: np.ndarray, segment: np.ndarray) -> np.ndarray:
    """Cumulative sum restarting at every segment (segments contiguous)."""
    if len(values) == 0:
        return np.zeros(0, dtype=np.float64)
    total = np.cumsum(values)
    starts = np.flatnonzero(np.r_[True, segment[1:] != segment[:-1]])
    offset = np.repeat(total[starts] - values[starts], np.diff(np.r_[starts, len(values)]))
    out: np.ndarray = total - offset
    return out


def row_at_or_before(key: np.ndarray, target_key: np.ndarray) -> np.ndarray:
    """Index of the last row whose key is <= target (rows sorted by key)."""
    return np.searchsorted(key, target_key, side="right") - 1


def stands_over(key: np.ndarray, stand: np.ndarray, ahead_frames: int) -> np.ndarray:
    """Stands at this row and at every row of the same segment over the next ahead_frames.

    A segment that ends earlier (track lost, log over) counts only for what it shows.
    """
    if len(key) == 0:
        return np.zeros(0, dtype=bool)
    last = row_at_or_before(key, key + ahead_frames)
    moving = np.r_[0, np.cumsum(~stand)]
    out: np.ndarray = stand & (moving[last + 1] - moving[np.arange(len(key))] == 0)
    return out
