"""Behaviour events from the behaviour classifier instead of trajectory geometry.

    model = perception.load_behaviour_model(cfg.perception.behaviour_model)
    events = model_events(tables, cfg, model)        # EVENT_COLUMNS, like build_events

Every vehicle track of `build_tracks` (the ego included) is rasterised on every
`every_frames`-th frame (and once in a segment too short to hold such a frame) exactly as
`audit.train.behaviour_samples` built the training rasters: heading-up, junction polygons,
the other road users' boxes, and the last `TRAIL_S` of the track as a trail. The rasters are
batch-predicted; per track segment the class probabilities are averaged over
`smooth_samples` neighbouring samples (centred) and every row takes the class of its nearest
sample, so a label can flip at most once per sample step. STOP comes from the trajectory
(`build_events`' rule: a stand lasting `lookahead_s`, outside junctions), because the model
has no stop class and the traffic-light rules need stops. The event geometry columns
(positions, headings, lateral offset, junction id, mean speed) are computed from the
trajectory exactly as in `build_events`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from audit.config import AuditConfig
from audit.ingest.tables import LogTables
from audit.signals.events import _CODE, _events_from_codes, _stop_rows, empty_events
from audit.signals.geometry import NO_JUNCTION
from audit.signals.tracks import EGO_TRACK_ID, build_tracks, frame_period_s, frames_for
from datalog.vocab import Behaviour

if TYPE_CHECKING:
    from perception import BehaviourModel

TRAIL_S = 2.0  # as audit.train.TRAIL_S: the trail the model was trained on
EGO_SIZE_M = (4.6, 2.0)  # the ego box of the training rasters (audit.train._vehicle_poses)
EVERY_FRAMES = 5  # rasterise every 5th frame: 2 Hz at 10 Hz logs
SMOOTH_SAMPLES = 3
CHUNK = 1024  # rasters held in memory at once (4 x 64 x 64 bytes each)


def model_events(
    tables: LogTables,
    cfg: AuditConfig,
    model: BehaviourModel,
    *,
    every_frames: int = EVERY_FRAMES,
    smooth_samples: int = SMOOTH_SAMPLES,
) -> pd.DataFrame:
    """Behaviour events (EVENT_COLUMNS) of the ego and every vehicle from `model`'s rasters."""
    if every_frames < 1 or smooth_samples < 1:
        raise ValueError("model_events: every_frames and smooth_samples must be >= 1")
    tracks = build_tracks(tables, cfg.signals, vehicles_only=True)
    if tracks.empty:
        return empty_events()
    rows = _sample_rows(tracks, every_frames)
    prob = _predict(tables, tracks, rows, model, cfg.perception.batch)
    prob = _smooth(prob, tracks["segment"].to_numpy(np.int64)[rows], smooth_samples)
    codes = np.array([_CODE[Behaviour(n)] for n in model.config.label_names], dtype=np.int64)
    code = codes[prob.argmax(axis=1)][_nearest_sample(tracks, rows)]
    outside = tracks["junction_id"].to_numpy(np.int64) == NO_JUNCTION
    code[_stop_rows(tracks) & outside] = _CODE[Behaviour.STOP]
    return _events_from_codes(tracks, code)


def _sample_rows(tracks: pd.DataFrame, every_frames: int) -> np.ndarray:
    """Rows on every `every_frames`-th frame, plus the middle row of a segment without one."""
    frame = tracks["frame"].to_numpy(np.int64)
    segment = tracks["segment"].to_numpy(np.int64)
    picked = frame % every_frames == 0
    has = np.bincount(segment, weights=picked, minlength=segment.max() + 1) > 0
    starts = np.flatnonzero(np.r_[True, segment[1:] != segment[:-1]])
    ends = np.r_[starts[1:], len(segment)]
    lonely = ~has[segment[starts]]
    picked[((starts + ends - 1) // 2)[lonely]] = True
    return np.flatnonzero(picked)


def _scene_poses(tables: LogTables) -> pd.DataFrame:
    """Every road user and the ego per frame (any class), sorted by frame: the `others`."""
    cols = ["frame", "track_id", "x_m", "y_m", "yaw_rad", "length_m", "width_m"]
    ego = tables.ego.assign(track_id=EGO_TRACK_ID, length_m=EGO_SIZE_M[0], width_m=EGO_SIZE_M[1])
    objects = tables.objects
    if tables.ego_id is not None:
        objects = objects[objects["track_id"] != tables.ego_id]
    poses = pd.concat([ego[cols], objects[cols]], ignore_index=True)
    return poses.sort_values("frame", kind="stable", ignore_index=True)


def _predict(
    tables: LogTables,
    tracks: pd.DataFrame,
    rows: np.ndarray,
    model: BehaviourModel,
    batch: int,
) -> np.ndarray:
    """Class probabilities (len(rows), n_classes) for the sampled track rows."""
    from perception.raster import Pose, RasterSpec, rasterize

    cfg = model.config
    spec = RasterSpec(cfg.input_height, float(cfg.arch.get("resolution_m", 0.5)))
    reach_m = spec.size_px * spec.resolution_m  # beyond the raster's half-diagonal, with room
    poses = _scene_poses(tables)
    scene = poses[["x_m", "y_m", "yaw_rad", "length_m", "width_m"]].to_numpy(np.float64)
    scene_tid = poses["track_id"].to_numpy(np.int64)
    bounds = np.searchsorted(poses["frame"].to_numpy(np.int64), np.arange(tables.n_frames + 1))
    areas = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in tables.junctions["polygon"]]
    areas = [a for a in areas if len(a) >= 3]
    centre = np.array([a.mean(axis=0) for a in areas]).reshape(-1, 2)
    radius = np.array([np.hypot(*(a - a.mean(axis=0)).T).max() for a in areas])
    tid = tracks["track_id"].to_numpy(np.int64)
    frame = tracks["frame"].to_numpy(np.int64)
    xy = tracks[["x_m", "y_m"]].to_numpy(np.float64)
    yaw = tracks["yaw_rad"].to_numpy(np.float64)
    size = tracks[["length_m", "width_m"]].to_numpy(np.float64)
    track_start = np.r_[0, np.flatnonzero(tid[1:] != tid[:-1]) + 1]
    first_of_row = track_start[np.searchsorted(track_start, np.arange(len(tid)), "right") - 1]
    trail = max(2, frames_for(TRAIL_S, frame_period_s(tables)))
    out = np.empty((len(rows), cfg.n_classes), dtype=np.float32)
    for lo in range(0, len(rows), CHUNK):
        chunk = rows[lo : lo + CHUNK]
        rasters = np.empty((len(chunk), cfg.input_channels, spec.size_px, spec.size_px), np.uint8)
        for j, i in enumerate(chunk):
            f = int(frame[i])
            a, b = bounds[min(f, tables.n_frames)], bounds[min(f + 1, tables.n_frames)]
            here = scene[a:b][scene_tid[a:b] != tid[i]]
            near = np.hypot(*(centre - xy[i]).T) < radius + reach_m
            own = EGO_SIZE_M if tid[i] == EGO_TRACK_ID else (size[i, 0], size[i, 1])
            rasters[j] = rasterize(
                Pose(float(xy[i, 0]), float(xy[i, 1]), float(yaw[i])),
                (float(own[0]), float(own[1])),
                others=here,
                areas=[areas[k] for k in np.flatnonzero(near)],
                trail_xy_m=xy[max(first_of_row[i], i - trail + 1) : i + 1],
                spec=spec,
            )
        out[lo : lo + len(chunk)] = model.predict(rasters, batch=batch).prob
    return out


def _smooth(prob: np.ndarray, segment: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average of the rows' probabilities inside each segment."""
    if window <= 1 or len(prob) == 0:
        return prob
    half = window // 2
    out = np.empty_like(prob)
    starts = np.flatnonzero(np.r_[True, segment[1:] != segment[:-1]])
    for s, e in zip(starts, np.r_[starts[1:], len(segment)]):
        csum = np.vstack([np.zeros((1, prob.shape[1])), np.cumsum(prob[s:e], axis=0)])
        idx = np.arange(e - s)
        lo, hi = np.maximum(idx - half, 0), np.minimum(idx + half + 1, e - s)
        out[s:e] = (csum[hi] - csum[lo]) / (hi - lo)[:, None]
    return out


def _nearest_sample(tracks: pd.DataFrame, rows: np.ndarray) -> np.ndarray:
    """For every track row, the index into `rows` of the nearest sample in its segment."""
    key = tracks["key"].to_numpy(np.int64)
    segment = tracks["segment"].to_numpy(np.int64)
    right = np.minimum(np.searchsorted(key[rows], key, "left"), len(rows) - 1)
    left = np.maximum(right - 1, 0)
    ok_r = segment[rows[right]] == segment
    ok_l = segment[rows[left]] == segment
    closer_l = np.abs(key - key[rows[left]]) <= np.abs(key[rows[right]] - key)
    out: np.ndarray = np.where(ok_l & (closer_l | ~ok_r), left, right)
    return out
