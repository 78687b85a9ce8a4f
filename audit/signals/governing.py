"""The light that governs the ego per frame, and the distance to its stop line.

Two sources, in order:

1. **Trigger volumes** (ingest's `tables.governing`): the ego stands inside a light's volume;
   the stop line is the volume's front edge along the ego's heading. This is all a lane-long
   box needs.
2. **The claim's own light** (`light_id` of any light-claim stream with `has_light`), where no
   volume holds the ego: CARLA's thin boxes across the approach lanes, a box a few metres deep,
   or lights with no volume at all. The claim names the light; the geometry must confirm it:
   the ego must actually drive into that light's junction, at most `approach_max_m` of travel
   ahead (or, where the log ends before it does, the junction's polygon lies at most that far
   ahead along the ego's heading). The stop line is where the ego's path enters the junction
   polygon. A claim naming a light whose junction the ego never approaches governs nothing.

A light's junction is the junction polygon nearest to its trigger volume's centre, or to the
light's own pose where the volume has no extent. Without junction polygons only source 1
applies (the log contract says so). Distances are from the ego pose (its box centre), like the
trigger-volume distances, and negative once the ego has passed the line.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from audit.ingest.tables import GOVERNING_COLUMNS, LogTables
from audit.signals.geometry import NO_JUNCTION, distance_to_polygon_m
from audit.signals.tracks import check_columns

# the ego still counts as governed this far past the stop line (it stops on the line)
STOP_LINE_OVERSHOOT_M = 2.0


def governing_light(
    tables: LogTables,
    s_m: np.ndarray,
    junction_id: np.ndarray,
    yaw_rad: np.ndarray,
    approach_max_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: the governing light id (0: none) and the stop-line distance (NaN: none).

    `s_m`, `junction_id`, `yaw_rad` are the ego track's per-frame arc length, junction and
    heading (frames 0..n-1).
    """
    light_id, stop_dist = _trigger_governing(tables)
    claimed = _claimed_light(tables)
    junction_of_light = light_junctions(tables.lights, tables.junctions)
    todo = (light_id == 0) & (claimed != 0)
    if not todo.any() or not junction_of_light:
        return light_id, stop_dist
    x = tables.ego["x_m"].to_numpy(np.float64)
    y = tables.ego["y_m"].to_numpy(np.float64)
    polygons = dict(zip(tables.junctions["junction_id"], tables.junctions["polygon"]))
    for lid in np.unique(claimed[todo]):
        jid = junction_of_light.get(int(lid))
        if jid is None:
            continue
        frames = np.flatnonzero(todo & (claimed == lid))
        dist = entry_distance_m(s_m, junction_id, jid, frames)
        unseen = np.isnan(dist)
        if unseen.any():
            f = frames[unseen]
            dist[unseen] = ray_distance_m(x[f], y[f], yaw_rad[f], polygons[jid])
        ok = (dist >= -STOP_LINE_OVERSHOOT_M) & (dist <= approach_max_m)
        light_id[frames[ok]] = int(lid)
        stop_dist[frames[ok]] = dist[ok]
    return light_id, stop_dist


def _trigger_governing(tables: LogTables) -> tuple[np.ndarray, np.ndarray]:
    n = tables.n_frames
    light_id = np.zeros(n, dtype=np.int64)
    stop_dist = np.full(n, np.nan)
    gov = tables.governing
    if len(gov):
        check_columns(gov, GOVERNING_COLUMNS, f"{tables.path}: governing light")
        frame = gov["frame"].to_numpy(np.int64)
        ok = (frame >= 0) & (frame < n)
        light_id[frame[ok]] = gov["light_id"].to_numpy(np.int64)[ok]
        stop_dist[frame[ok]] = gov["stop_dist_m"].to_numpy(np.float64)[ok]
    # a volume without a finite stop line governs nothing
    light_id[~np.isfinite(stop_dist)] = 0
    return light_id, stop_dist


def _claimed_light(tables: LogTables) -> np.ndarray:
    """Per frame the light a claim stream names (streams in name order; 0: none)."""
    n = tables.n_frames
    out = np.zeros(n, dtype=np.int64)
    known = set(tables.lights["light_id"].astype(np.int64).tolist())
    for source in sorted(tables.light_claims):
        claims = tables.light_claims[source]
        if claims.empty or "light_id" not in claims.columns:
            continue
        f = claims["frame"].to_numpy(np.int64)
        lid = claims["light_id"].to_numpy(np.int64)
        ok = claims["has_light"].to_numpy(bool) & (f >= 0) & (f < n) & np.isin(lid, list(known))
        ok[ok] = out[f[ok]] == 0
        out[f[ok]] = lid[ok]
    return out


def light_junctions(lights: pd.DataFrame, junctions: pd.DataFrame) -> dict[int, int]:
    """light id -> the junction nearest to its trigger volume (or pose, without a volume)."""
    if lights.empty or junctions.empty:
        return {}
    has_volume = (lights["trigger_length_m"] > 0) & (lights["trigger_width_m"] > 0)
    px = np.where(has_volume, lights["trigger_x_m"], lights["x_m"]).astype(np.float64)
    py = np.where(has_volume, lights["trigger_y_m"], lights["y_m"]).astype(np.float64)
    dist = np.stack(
        [
            distance_to_polygon_m(px, py, np.asarray(poly, dtype=np.float64))
            for poly in junctions["polygon"]
        ],
        axis=1,
    )
    finite = np.isfinite(dist).any(axis=1)
    best = np.argmin(np.where(np.isfinite(dist), dist, np.inf), axis=1)
    jids = junctions["junction_id"].to_numpy(np.int64)
    ids = lights["light_id"].to_numpy(np.int64)
    return {int(i): int(jids[b]) for i, b, ok in zip(ids, best, finite) if ok}


def entry_distance_m(
    s_m: np.ndarray, junction_id: np.ndarray, jid: int, frames: np.ndarray
) -> np.ndarray:
    """Travel from each frame to where the ego's path enters junction `jid` (negative once
    inside: travel since the entry). NaN where the ego enters another junction first or the
    log ends before it enters."""
    n = len(s_m)
    idx = np.arange(n)
    inside = junction_id == jid
    elsewhere = (junction_id != NO_JUNCTION) & ~inside
    # next frame at or after f inside jid / inside another junction (n: none)
    next_in = np.minimum.accumulate(np.where(inside, idx, n)[::-1])[::-1]
    next_other = np.minimum.accumulate(np.where(elsewhere, idx, n)[::-1])[::-1]
    # first frame of the inside run that contains f (for frames inside)
    run_start = np.maximum.accumulate(np.where(~inside, idx + 1, 0))
    f = np.asarray(frames, dtype=np.int64)
    out = np.full(len(f), np.nan)
    now_in = inside[f]
    out[now_in] = -(s_m[f[now_in]] - s_m[np.minimum(run_start[f[now_in]], n - 1)])
    ahead = ~now_in & (next_in[f] < n) & (next_in[f] < next_other[f])
    out[ahead] = s_m[next_in[f[ahead]]] - s_m[f[ahead]]
    return out


def ray_distance_m(
    x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray, polygon: np.ndarray
) -> np.ndarray:
    """Distance along each heading ray to the polygon's boundary (0 inside, NaN: missed)."""
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    out = np.full(len(x_m), np.nan)
    if len(poly) < 3 or len(x_m) == 0:
        return out
    ax, ay = poly[:, 0][None, :], poly[:, 1][None, :]
    ex = np.roll(poly[:, 0], -1)[None, :] - ax
    ey = np.roll(poly[:, 1], -1)[None, :] - ay
    dx, dy = np.cos(yaw_rad)[:, None], np.sin(yaw_rad)[:, None]
    qx, qy = ax - x_m[:, None], ay - y_m[:, None]
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qx * ey - qy * ex) / denom  # along the ray
        u = (qx * dy - qy * dx) / denom  # along the edge
    hit = (np.abs(denom) > 1e-12) & (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
    t = np.where(hit, t, np.inf).min(axis=1)
    out[np.isfinite(t)] = t[np.isfinite(t)]
    out[distance_to_polygon_m(x_m, y_m, poly) == 0.0] = 0.0
    return out
