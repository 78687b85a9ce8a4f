"""The rasteriser: centred, heading-up, left on the left, independent of the map heading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.raster import (
    RASTER_CHANNELS,
    Pose,
    RasterSpec,
    box_corners,
    rasterize,
    to_vehicle_frame,
)

OTHERS = RASTER_CHANNELS.index("others")
SELF = RASTER_CHANNELS.index("self")
ROAD = RASTER_CHANNELS.index("road")
TRAIL = RASTER_CHANNELS.index("trail")


def _centroid(mask: np.ndarray) -> tuple[float, float]:
    rows, cols = np.nonzero(mask)
    assert len(rows), "empty channel"
    return float(rows.mean()), float(cols.mean())


def _world(pose: Pose, forward_m: float, left_m: float) -> tuple[float, float]:
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    return pose.x_m + c * forward_m - s * left_m, pose.y_m + s * forward_m + c * left_m


def test_vehicle_frame_of_a_point_ahead_and_left() -> None:
    pose = Pose(10.0, 5.0, math.pi / 2)  # heading north
    vf = to_vehicle_frame(np.array([[10.0, 8.0], [7.0, 5.0]]), pose)
    assert np.allclose(vf, [[3.0, 0.0], [0.0, 3.0]])


def test_own_box_is_centred_and_heading_up() -> None:
    spec = RasterSpec(size_px=64, resolution_m=0.5)
    r = rasterize(Pose(3.0, -2.0, 1.1), (4.0, 2.0), spec=spec)
    assert r.shape == (len(RASTER_CHANNELS), 64, 64) and r.dtype == np.uint8
    rows, cols = np.nonzero(r[SELF])
    assert _centroid(r[SELF]) == pytest.approx((32.0, 32.0), abs=0.6)
    assert np.ptp(rows) > np.ptp(cols)  # 4 m long, 2 m wide: taller than wide


@pytest.mark.parametrize("yaw", [0.0, 0.7, math.pi / 2, -2.5])
def test_car_ahead_is_above_and_car_to_the_left_is_left(yaw: float) -> None:
    pose = Pose(100.0, 50.0, yaw)
    ahead = (*_world(pose, 8.0, 0.0), yaw, 4.0, 2.0)
    left = (*_world(pose, 0.0, 6.0), yaw, 4.0, 2.0)
    r_ahead = rasterize(pose, (4.0, 2.0), others=np.array([ahead]))
    r_left = rasterize(pose, (4.0, 2.0), others=np.array([left]))
    assert _centroid(r_ahead[OTHERS]) == pytest.approx((32.0 - 16.0, 32.0), abs=0.6)
    assert _centroid(r_left[OTHERS]) == pytest.approx((32.0, 32.0 - 12.0), abs=0.6)


def test_rotating_the_world_does_not_change_the_raster() -> None:
    def scene(theta: float) -> np.ndarray:
        rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
        junction = np.array([[5.0, -5.0], [15.0, -5.0], [15.0, 5.0], [5.0, 5.0]]) @ rot.T
        trail = np.array([[-6.0, 0.0], [-3.0, 0.0], [0.0, 0.0]]) @ rot.T
        other = np.array([[10.0, 3.5]]) @ rot.T
        return rasterize(
            Pose(0.0, 0.0, theta),
            (4.5, 1.9),
            others=np.array([[*other[0], theta + 0.3, 4.0, 2.0]]),
            areas=[junction],
            trail_xy_m=trail,
        )

    a, b = scene(0.0), scene(2.1)
    for ch in range(len(RASTER_CHANNELS)):
        assert a[ch].any()
        # rounding at polygon edges may move a pixel or two, never more
        assert np.sum(a[ch] != b[ch]) <= 0.1 * max(1, np.sum(a[ch] > 0)) + 4


def test_trail_lies_behind_the_vehicle() -> None:
    pose = Pose(0.0, 0.0, 0.0)
    r = rasterize(pose, (4.0, 2.0), trail_xy_m=np.array([[-10.0, 0.0], [-2.0, 0.0]]))
    rows, cols = np.nonzero(r[TRAIL])
    assert rows.min() > 32 and np.all(np.abs(cols - 32) <= 1)


def test_far_vehicles_and_degenerate_polygons_are_ignored() -> None:
    r = rasterize(
        Pose(0.0, 0.0, 0.0),
        (4.0, 2.0),
        others=np.array([[500.0, 0.0, 0.0, 4.0, 2.0]]),
        areas=[np.array([[0.0, 0.0], [1.0, 1.0]])],
    )
    assert not r[OTHERS].any() and not r[ROAD].any()


def test_box_corners() -> None:
    corners = box_corners(1.0, 2.0, math.pi / 2, 4.0, 2.0)
    assert np.allclose(sorted(corners[:, 1]), [0.0, 0.0, 4.0, 4.0])
    assert np.allclose(sorted(corners[:, 0]), [0.0, 0.0, 2.0, 2.0])
