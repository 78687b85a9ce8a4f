"""Vectorised plane geometry: angles, frames, polygons. Arrays in, arrays out (map frame, m)."""

from __future__ import annotations

import numpy as np
import pandas as pd

NO_JUNCTION = -1


def wrap_rad(angle_rad: np.ndarray) -> np.ndarray:
    """Angles wrapped into [-pi, pi)."""
    return (np.asarray(angle_rad, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def crossing_angle_rad(a_rad: np.ndarray, b_rad: np.ndarray) -> np.ndarray:
    """Angle between two headings folded into [0, pi/2]: 0 same or opposite, pi/2 across."""
    diff = np.abs(wrap_rad(np.asarray(a_rad) - np.asarray(b_rad)))
    folded: np.ndarray = np.minimum(diff, np.pi - diff)
    return folded


def to_local(
    dx_m: np.ndarray, dy_m: np.ndarray, yaw_rad: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Offsets in the frame of a heading: (along, lateral), lateral positive to the left."""
    cos, sin = np.cos(yaw_rad), np.sin(yaw_rad)
    return cos * dx_m + sin * dy_m, -sin * dx_m + cos * dy_m


def points_in_polygon(x_m: np.ndarray, y_m: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd ray casting for many points against one polygon of shape (n, 2)."""
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    inside = np.zeros(len(x_m), dtype=bool)
    if len(poly) < 3 or len(x_m) == 0:
        return inside
    box = _in_box(x_m, y_m, poly, 0.0)
    if not box.any():
        return inside
    px, py = x_m[box][:, None], y_m[box][:, None]
    x1, y1 = poly[:, 0][None, :], poly[:, 1][None, :]
    x2, y2 = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
    straddles = (y1 > py) != (y2 > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
    crossings = np.count_nonzero(straddles & (px < x_cross), axis=1)
    inside[box] = crossings % 2 == 1
    return inside


def distance_to_polygon_m(x_m: np.ndarray, y_m: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Distance of each point to a polygon's area (0 inside)."""
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    x_m, y_m = np.asarray(x_m, dtype=np.float64), np.asarray(y_m, dtype=np.float64)
    if len(poly) == 0:
        return np.full(len(x_m), np.inf)
    ax, ay = poly[:, 0][None, :], poly[:, 1][None, :]
    bx, by = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
    px, py = x_m[:, None], y_m[:, None]
    ex, ey = bx - ax, by - ay
    length2 = np.maximum(ex * ex + ey * ey, 1e-12)
    t = np.clip(((px - ax) * ex + (py - ay) * ey) / length2, 0.0, 1.0)
    dist = np.hypot(px - (ax + t * ex), py - (ay + t * ey)).min(axis=1)
    dist[points_in_polygon(x_m, y_m, poly)] = 0.0
    out: np.ndarray = dist
    return out


def junction_of_points(
    x_m: np.ndarray, y_m: np.ndarray, junctions: pd.DataFrame, margin_m: float = 0.0
) -> np.ndarray:
    """The junction id each point lies in (within margin_m of its polygon), else NO_JUNCTION.

    Junction polygons do not overlap on a sane map; where they do, the first listed wins.
    """
    x_m, y_m = np.asarray(x_m, dtype=np.float64), np.asarray(y_m, dtype=np.float64)
    out = np.full(len(x_m), NO_JUNCTION, dtype=np.int64)
    for jid, polygon in zip(junctions["junction_id"], junctions["polygon"]):
        poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
        free = (out == NO_JUNCTION) & _in_box(x_m, y_m, poly, margin_m)
        if not free.any():
            continue
        idx = np.flatnonzero(free)
        if margin_m > 0.0:
            hit = distance_to_polygon_m(x_m[idx], y_m[idx], poly) <= margin_m
        else:
            hit = points_in_polygon(x_m[idx], y_m[idx], poly)
        out[idx[hit]] = int(jid)
    return out


def box_polygon_distance_m(box: tuple[float, float, float, float], polygon: np.ndarray) -> float:
    """Distance between an axis-aligned box (min_x, min_y, max_x, max_y) and a polygon's area.

    Exact unless a box edge crosses a polygon edge with no vertex of either inside the other
    (a thin box straddling a thin polygon), where it overestimates.
    """
    min_x, min_y, max_x, max_y = box
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    if len(poly) == 0:
        return float("inf")
    corners_x = np.array([min_x, max_x, max_x, min_x, (min_x + max_x) / 2])
    corners_y = np.array([min_y, min_y, max_y, max_y, (min_y + max_y) / 2])
    from_corners = distance_to_polygon_m(corners_x, corners_y, poly).min()
    dx = np.maximum(np.maximum(min_x - poly[:, 0], poly[:, 0] - max_x), 0.0)
    dy = np.maximum(np.maximum(min_y - poly[:, 1], poly[:, 1] - max_y), 0.0)
    from_vertices = np.hypot(dx, dy).min()
    return float(min(from_corners, from_vertices))


def _in_box(x_m: np.ndarray, y_m: np.ndarray, poly: np.ndarray, margin_m: float) -> np.ndarray:
    lo, hi = poly.min(axis=0) - margin_m, poly.max(axis=0) + margin_m
    inside: np.ndarray = (x_m >= lo[0]) & (x_m <= hi[0]) & (y_m >= lo[1]) & (y_m <= hi[1])
    return inside
