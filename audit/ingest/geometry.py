"""Traffic-light geometry: trigger volumes in the map frame, the governing light per frame,
and junctions approximated around trigger volumes when the log has no junction topic.

Assumptions (CARLA's layout): a light's trigger volume is a box on the lane that approaches
it, with the light's heading as its orientation; `trigger_volume.center` is relative to the
light's pose and `size` holds full extents. A vehicle governed by a light drives through its
trigger volume towards the junction, so the stop line is the volume's front edge in the
direction of travel: the far edge met along the ego's heading.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from audit.ingest.decode import yaw_from_quaternion
from audit.ingest.tables import GOVERNING_COLUMNS, JUNCTION_COLUMNS, LIGHT_COLUMNS

APPROX_JUNCTION_DEPTH_M = 20.0  # how far beyond a stop line the approximated junction reaches
APPROX_JUNCTION_MIN_WIDTH_M = 12.0


def lights_table(lights: Mapping[int, tuple[float, ...]]) -> pd.DataFrame:
    """LIGHT_COLUMNS from (x, y, qx, qy, qz, qw, cx, cy, size_x, size_y) per light id."""
    ids = np.asarray(sorted(lights), dtype=np.int64)
    a = np.asarray([lights[i] for i in ids], dtype=np.float64).reshape(-1, 10)
    yaw = yaw_from_quaternion(a[:, 2], a[:, 3], a[:, 4], a[:, 5])
    c, s = np.cos(yaw), np.sin(yaw)
    # the trigger centre is in the light's frame: rotate by its yaw, add its position
    tx = a[:, 0] + c * a[:, 6] - s * a[:, 7]
    ty = a[:, 1] + s * a[:, 6] + c * a[:, 7]
    df = pd.DataFrame(
        {
            "light_id": ids,
            "x_m": a[:, 0],
            "y_m": a[:, 1],
            "yaw_rad": yaw,
            "trigger_x_m": tx,
            "trigger_y_m": ty,
            "trigger_yaw_rad": yaw,
            "trigger_length_m": np.abs(a[:, 8]),
            "trigger_width_m": np.abs(a[:, 9]),
        }
    )
    return df.astype(LIGHT_COLUMNS)


def empty_lights() -> pd.DataFrame:
    return pd.DataFrame({k: pd.Series(dtype=v) for k, v in LIGHT_COLUMNS.items()})


def governing_table(ego: pd.DataFrame, lights: pd.DataFrame) -> pd.DataFrame:
    """GOVERNING_COLUMNS: per frame the light whose trigger volume holds the ego (0: none).

    Where volumes overlap, the one with the nearest stop line wins.
    """
    n = len(ego)
    frame = ego["frame"].to_numpy(dtype=np.int64)
    light_id = np.zeros(n, dtype=np.int64)
    dist = np.full(n, np.nan)
    if n and len(lights):
        inside, stop = _trigger_hits(ego, lights)
        cand = np.where(inside, stop, np.inf)
        best = np.argmin(cand, axis=1)
        has = inside.any(axis=1)
        ids = lights["light_id"].to_numpy(dtype=np.int64)
        light_id[has] = ids[best[has]]
        dist[has] = cand[np.flatnonzero(has), best[has]]
    df = pd.DataFrame({"frame": frame, "light_id": light_id, "stop_dist_m": dist})
    return df.astype(GOVERNING_COLUMNS)


def _trigger_hits(ego: pd.DataFrame, lights: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """(inside, stop_dist_m), both (n_frames, n_lights)."""
    ex = ego["x_m"].to_numpy(dtype=np.float64)[:, None]
    ey = ego["y_m"].to_numpy(dtype=np.float64)[:, None]
    eyaw = ego["yaw_rad"].to_numpy(dtype=np.float64)[:, None]
    tyaw = lights["trigger_yaw_rad"].to_numpy(dtype=np.float64)[None, :]
    half_l = lights["trigger_length_m"].to_numpy(dtype=np.float64)[None, :] / 2
    half_w = lights["trigger_width_m"].to_numpy(dtype=np.float64)[None, :] / 2
    dx = ex - lights["trigger_x_m"].to_numpy(dtype=np.float64)[None, :]
    dy = ey - lights["trigger_y_m"].to_numpy(dtype=np.float64)[None, :]
    c, s = np.cos(tyaw), np.sin(tyaw)
    u = c * dx + s * dy  # ego position in the volume's frame
    v = -s * dx + c * dy
    inside = (np.abs(u) <= half_l) & (np.abs(v) <= half_w)
    du = np.cos(eyaw - tyaw)  # ego heading in the volume's frame
    dv = np.sin(eyaw - tyaw)
    # the stop line is the edge across the axis the ego mostly drives along
    along_u = np.abs(du) >= np.abs(dv)
    comp = np.where(along_u, du, dv)
    pos = np.where(along_u, u, v)
    half = np.where(along_u, half_l, half_w)
    sign = np.where(comp >= 0, 1.0, -1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        stop = (half - sign * pos) / np.abs(comp)
    return inside, np.maximum(stop, 0.0)


def approximate_junctions(lights: pd.DataFrame) -> pd.DataFrame:
    """One signalized junction per light: a box beyond its stop line, on the light's side.

    Travel is taken as going from the trigger volume towards the light (lights stand at the
    junction), along the volume's axis closest to that direction.
    """
    rows: list[tuple[int, bool, np.ndarray]] = []
    for light in lights.itertuples(index=False):
        rows.append((int(light.light_id), True, _junction_box(light)))
    return junctions_frame(rows)


def _junction_box(light: object) -> np.ndarray:
    tx, ty = float(light.trigger_x_m), float(light.trigger_y_m)  # type: ignore[attr-defined]
    yaw = float(light.trigger_yaw_rad)  # type: ignore[attr-defined]
    half_l = float(light.trigger_length_m) / 2  # type: ignore[attr-defined]
    half_w = float(light.trigger_width_m) / 2  # type: ignore[attr-defined]
    ax_u = np.array([np.cos(yaw), np.sin(yaw)])
    ax_v = np.array([-np.sin(yaw), np.cos(yaw)])
    to_light = np.array([float(light.x_m) - tx, float(light.y_m) - ty])  # type: ignore[attr-defined]
    pu, pv = float(to_light @ ax_u), float(to_light @ ax_v)
    if abs(pu) >= abs(pv):
        d, side, half_along, half_across = ax_u * (1.0 if pu >= 0 else -1.0), ax_v, half_l, half_w
    else:
        d, side, half_along, half_across = ax_v * (1.0 if pv >= 0 else -1.0), ax_u, half_w, half_l
    stop = np.array([tx, ty]) + d * half_along
    w = max(APPROX_JUNCTION_MIN_WIDTH_M, 2 * half_across) / 2
    far = stop + d * APPROX_JUNCTION_DEPTH_M
    return np.array([stop - side * w, stop + side * w, far + side * w, far - side * w])


def junctions_frame(rows: list[tuple[int, bool, np.ndarray]]) -> pd.DataFrame:
    df = pd.DataFrame(
        {
            "junction_id": pd.Series([r[0] for r in rows], dtype="int64"),
            "signalized": pd.Series([r[1] for r in rows], dtype="bool"),
            "polygon": pd.Series([r[2] for r in rows], dtype="object"),
        }
    )
    return df.astype(JUNCTION_COLUMNS)
