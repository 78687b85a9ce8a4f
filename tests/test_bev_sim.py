"""The surround rig of the simulator (audit.sim.surround) on hand-made frames: the bird's-eye
truth puts each road user where it stands, the cameras see it in the right picture, animals
are drawn as what they are and never count as vehicles, and the topics read back."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from audit.ingest.surround import decode_grid, read_bev_truth, read_surround
from audit.ingest.write import BagWriter, Kind, OdometryRecord
from audit.sim.surround import (
    BEV_CELL_M,
    BEV_CELLS,
    DRIVABLE,
    MARKING,
    OTHER,
    SURROUND_CAMERAS,
    VEHICLE,
    RoadRaster,
    SurroundRenderer,
    add_surround_topics,
    bev_truth,
    encode_png,
    write_surround_frame,
)
from audit.sim.world import Frame, SimObject

CAR, ANIMAL = 6, 1  # derived_object_msgs classifications


def _road() -> RoadRaster:
    """A 400 m square of verge with a 10 m wide road along map x through y = 0, marked at y = 0."""
    res = 0.25
    img = np.zeros((1600, 1600), dtype=np.uint8)
    row = lambda y: round((200.0 - y) / res)  # noqa: E731
    img[row(5.0) : row(-5.0)] = DRIVABLE
    img[row(0.3) : row(-0.3)] = MARKING
    return RoadRaster(img, -200.0, 200.0, res)


def _obj(ident: int, cls: int, x: float, y: float, dims: tuple[float, float, float]) -> SimObject:
    return SimObject(ident, f"v{ident}", cls, x, y, 0.0, 0.0, *dims, "e", 0)


def _frame(objects: tuple[SimObject, ...], yaw: float = 0.0) -> Frame:
    return Frame(0, 0.0, -2.0, yaw, 5.0, "e", objects, False, 0, 0, math.nan, None, ())


def _cell(fwd: float, left: float) -> tuple[int, int]:
    half = BEV_CELLS * BEV_CELL_M / 2.0
    return int((half - fwd) / BEV_CELL_M), int((half - left) / BEV_CELL_M)


def test_truth_marks_vehicles_where_they_stand_and_animals_as_other() -> None:
    car = _obj(1, CAR, 20.0, -2.0, (4.5, 1.8, 1.5))  # 20 m ahead of the ego, same lane
    deer = _obj(2, ANIMAL, -15.0, 1.0, (1.2, 0.5, 0.9))  # 15 m behind, 3 m to the left
    grid = bev_truth(_road(), _frame((car, deer)))
    assert grid.shape == (BEV_CELLS, BEV_CELLS)
    assert grid[_cell(20.0, 0.0)] == VEHICLE
    assert grid[_cell(20.0, 3.0)] != VEHICLE
    assert grid[_cell(-15.0, 3.0)] == OTHER  # the animal's footprint is not road, not vehicle
    assert grid[_cell(-15.0, 6.0)] == DRIVABLE
    assert grid[_cell(0.0, 2.1)] == MARKING  # the marking at map y = 0 is 2 m left of the ego
    assert grid[_cell(0.0, 20.0)] == OTHER  # verge
    vehicle_cells = int((grid == VEHICLE).sum())
    assert 4.5 * 1.8 / BEV_CELL_M**2 * 0.7 < vehicle_cells < 4.5 * 1.8 / BEV_CELL_M**2 * 1.5


def test_truth_turns_with_the_ego() -> None:
    car = _obj(1, CAR, 0.0, 18.0, (4.5, 1.8, 1.5))  # north of the ego
    grid = bev_truth(_road(), _frame((car,), yaw=math.pi / 2))  # the ego heads north
    assert grid[_cell(20.0, 0.0)] == VEHICLE


def _pictures(objects: tuple[SimObject, ...]) -> list[np.ndarray]:
    r = SurroundRenderer(_road(), seed=3, quality=95)
    return [cv2.imdecode(np.frombuffer(b, np.uint8), 1) for b in r.render(0, _frame(objects))]


def test_each_road_user_shows_in_the_camera_that_faces_it() -> None:
    empty = _pictures(())
    names = [n for n, _ in SURROUND_CAMERAS]
    car = _obj(1, CAR, 12.0, -2.0, (4.5, 1.8, 1.5))  # ahead
    behind = _obj(3, CAR, -12.0, -2.0, (4.5, 1.8, 1.5))
    with_cars = _pictures((car, behind))
    changed = [  # pixels the cars changed (same seed: the same sensor noise in both)
        int((np.abs(a.astype(int) - b.astype(int)).max(axis=2) > 40).sum())
        for a, b in zip(with_cars, empty, strict=True)
    ]
    assert changed[names.index("front")] > 40
    assert changed[names.index("back")] > 40
    assert changed[names.index("front_left")] < 5
    assert changed[names.index("back_right")] < 5


def test_animals_are_drawn_as_animals() -> None:
    deer = _pictures((_obj(2, ANIMAL, 8.0, -2.0, (1.2, 0.5, 0.9)),))
    car = _pictures((_obj(2, CAR, 8.0, -2.0, (1.2, 0.5, 0.9)),))
    front = [n for n, _ in SURROUND_CAMERAS].index("front")
    brownish = lambda img: int(  # noqa: E731
        ((img[..., 2] > img[..., 1] + 25) & (img[..., 1] > img[..., 0] + 15)).sum()
    )
    assert brownish(deer[front]) > 10 * max(1, brownish(car[front]))


def test_rig_topics_read_back(tmp_path: Path) -> None:
    road = _road()
    frames = [_frame((_obj(1, CAR, 15.0 + k, -2.0, (4.5, 1.8, 1.5)),)) for k in range(3)]
    r = SurroundRenderer(road, seed=1, quality=80)
    path = tmp_path / "rig.mcap"
    stamps = [1_000_000_000 + k * 100_000_000 for k in range(3)]
    with BagWriter(path) as w:
        w.add_topic("/carla/ego_vehicle/odometry", Kind.ODOMETRY)
        add_surround_topics(w, stamps[0])
        for k, (ns, f) in enumerate(zip(stamps, frames, strict=True)):
            w.write("/carla/ego_vehicle/odometry", ns, OdometryRecord(0.0, -2.0, 0.0, 5.0))
            write_surround_frame(w, ns, r.render(k, f), encode_png(bev_truth(road, f)))
    names = [n for n, _ in SURROUND_CAMERAS]
    got = read_surround(path, names, np.asarray(stamps))
    assert not hasattr(got, "why"), getattr(got, "why", "")
    assert list(got.frames) == [0, 1, 2]  # type: ignore[union-attr]
    cams = {c.name: c for c in got.cameras}  # type: ignore[union-attr]
    assert cams["front_left"].yaw_rad == pytest.approx(math.radians(60.0))
    assert cams["back"].z_m == pytest.approx(1.8)
    assert (cams["front"].f_px, cams["front"].cx, cams["front"].cy) == (64.0, 64.0, 48.0)
    images = got.images([0, 2])  # type: ignore[union-attr]
    assert images.shape == (2, 6, 96, 128, 3)
    truth_ns, payloads = read_bev_truth(path)
    assert list(truth_ns) == stamps
    assert decode_grid(payloads[0])[_cell(15.0, 0.0)] == VEHICLE


def test_a_log_without_the_rig_names_what_is_missing(tmp_path: Path) -> None:
    path = tmp_path / "plain.mcap"
    with BagWriter(path) as w:
        w.add_topic("/carla/ego_vehicle/odometry", Kind.ODOMETRY)
        w.write("/carla/ego_vehicle/odometry", 1, OdometryRecord(0.0, 0.0, 0.0, 0.0))
    got = read_surround(path, ["front"], np.asarray([1]))
    assert "rgb_surround_front" in got.why  # type: ignore[union-attr]
