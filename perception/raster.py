"""Bird's-eye rasters centred on one vehicle and rotated heading-up, from plain arrays.

Map frame: x east, y north, yaw counter-clockwise from x (metres, radians). In the raster the
vehicle sits at the centre, its heading points to the top row and its left is the image's
left, so a left turn bends to the left of the picture whatever the map heading.

Channels (uint8, 0 or 255): `road` (road / junction polygons), `others` (boxes of the other
vehicles), `self` (the vehicle's own box), `trail` (its past positions as a polyline).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

RASTER_CHANNELS = ("road", "others", "self", "trail")
RASTER_SIZE_PX = 64
_SHIFT = 4  # cv2 fixed-point bits: sub-pixel polygon corners
_SCALE = 1 << _SHIFT


@dataclass(frozen=True)
class RasterSpec:
    size_px: int = RASTER_SIZE_PX
    resolution_m: float = 0.5  # metres per pixel: 64 px cover 32 m


@dataclass(frozen=True)
class Pose:
    x_m: float
    y_m: float
    yaw_rad: float


def to_vehicle_frame(points_xy_m: np.ndarray, pose: Pose) -> np.ndarray:
    """(n, 2) map points -> (n, 2) (forward_m, left_m) in the vehicle's frame."""
    d = np.asarray(points_xy_m, dtype=np.float64).reshape(-1, 2) - (pose.x_m, pose.y_m)
    c, s = np.cos(pose.yaw_rad), np.sin(pose.yaw_rad)
    forward = c * d[:, 0] + s * d[:, 1]
    left = -s * d[:, 0] + c * d[:, 1]
    return np.stack([forward, left], axis=1)


def to_pixels(points_xy_m: np.ndarray, pose: Pose, spec: RasterSpec) -> np.ndarray:
    """(n, 2) map points -> (n, 2) float (col, row); forward is up, left is left."""
    vf = to_vehicle_frame(points_xy_m, pose)
    half = spec.size_px / 2.0
    col = half - vf[:, 1] / spec.resolution_m
    row = half - vf[:, 0] / spec.resolution_m
    return np.stack([col, row], axis=1)


def box_corners(
    x_m: float, y_m: float, yaw_rad: float, length_m: float, width_m: float
) -> np.ndarray:
    """(4, 2) corners of an oriented box in the map frame."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    hl, hw = length_m / 2.0, width_m / 2.0
    local = np.array([[hl, hw], [hl, -hw], [-hl, -hw], [-hl, hw]])
    rot = np.array([[c, -s], [s, c]])
    out: np.ndarray = local @ rot.T + (x_m, y_m)
    return out


def _fixed(pixels: np.ndarray) -> np.ndarray:
    out: np.ndarray = np.round(pixels * _SCALE).astype(np.int32).reshape(-1, 1, 2)
    return out


def _fill(canvas: np.ndarray, polygons_px: Sequence[np.ndarray]) -> None:
    if polygons_px:
        cv2.fillPoly(canvas, [_fixed(p) for p in polygons_px], 255, cv2.LINE_8, _SHIFT)


def rasterize(
    pose: Pose,
    size_m: tuple[float, float],
    *,
    others: np.ndarray | None = None,
    areas: Sequence[np.ndarray] = (),
    trail_xy_m: np.ndarray | None = None,
    spec: RasterSpec | None = None,
) -> np.ndarray:
    """One raster, uint8 (len(RASTER_CHANNELS), size_px, size_px).

    pose, size_m: the vehicle (centre, heading) and its (length_m, width_m).
    others: (n, 5) rows x_m, y_m, yaw_rad, length_m, width_m of the other vehicles.
    areas: polygons (k, 2) in the map frame: roads, junctions.
    trail_xy_m: (m, 2) past positions, oldest first.
    """
    spec = spec or RasterSpec()
    n = spec.size_px
    out = np.zeros((len(RASTER_CHANNELS), n, n), dtype=np.uint8)
    _fill(out[0], [to_pixels(a, pose, spec) for a in areas if len(a) >= 3])
    if others is not None and len(others):
        boxes = np.asarray(others, dtype=np.float64).reshape(-1, 5)
        # Skip boxes far outside the raster: cheap, and keeps cv2 coordinates small.
        reach_m = spec.size_px * spec.resolution_m
        near = np.hypot(boxes[:, 0] - pose.x_m, boxes[:, 1] - pose.y_m) < reach_m
        _fill(out[1], [to_pixels(box_corners(*b), pose, spec) for b in boxes[near]])
    own = box_corners(pose.x_m, pose.y_m, pose.yaw_rad, size_m[0], size_m[1])
    _fill(out[2], [to_pixels(own, pose, spec)])
    if trail_xy_m is not None and len(trail_xy_m) >= 2:
        pts = _fixed(to_pixels(np.asarray(trail_xy_m), pose, spec))
        cv2.polylines(out[3], [pts], False, 255, 1, cv2.LINE_8, _SHIFT)
    return out
