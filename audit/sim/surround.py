"""The paper's surround rig: six cameras around the ego and the bird's-eye ground truth.

Six pinhole cameras on the ego's roof (`SURROUND_HEIGHT_M` above its centre) at yaw -120,
-60, 0, 60, 120 and 180 deg (counter-clockwise from the heading, ROS convention), each with a
90 deg horizontal field of view, no pitch, principal point at the image centre. Unlike the
front camera (`audit.sim.render`, a straight road ahead), the surround pictures are drawn from
the road network itself: the ground of every pixel below the horizon is looked up in a raster
of the map (drivable area, lane markings, verge), and every road user is a shaded solid of its
own size: vehicles a body with a dark cabin, animals a brown body on four legs with a head.

The bird's-eye ground truth is the paper's 100 m x 100 m grid around the ego (0.5 m cells,
`BEV_CELLS` x `BEV_CELLS`), row 0 the far edge ahead, column 0 the far edge on the left, one
class code per cell: 0 other, 1 drivable area, 2 lane marking, 3 vehicle (animals and
any other obstacle are "other": no vehicle cell ever marks one).

Every random draw (sensor noise) comes from its own stream, seeded with (seed, frame, camera,
`_STREAM`), so a log written without the rig keeps the front camera's stream untouched.
"""

from __future__ import annotations

import itertools
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from audit.errors import SimulationError
from audit.ingest.write import (
    BagWriter,
    CameraInfoRecord,
    CompressedImageRecord,
    Kind,
    TfRecord,
    TransformRecord,
)
from audit.sim.world import Frame, SimObject

# (name, yaw in degrees counter-clockwise from the ego's heading), in the paper's order
SURROUND_CAMERAS: tuple[tuple[str, float], ...] = (
    ("back_right", -120.0),
    ("front_right", -60.0),
    ("front", 0.0),
    ("front_left", 60.0),
    ("back_left", 120.0),
    ("back", 180.0),
)
SURROUND_HEIGHT_M = 1.8
SURROUND_WIDTH = 128
SURROUND_HEIGHT = 96
BEV_RANGE_M = 100.0  # side of the square grid, the ego at its centre
BEV_CELL_M = 0.5
BEV_CELLS = round(BEV_RANGE_M / BEV_CELL_M)
BEV_CLASSES: tuple[str, ...] = ("other", "drivable_area", "lane_marking", "vehicle")
OTHER, DRIVABLE, MARKING, VEHICLE = range(4)
# derived_object_msgs classifications drawn (and counted in the grid) as vehicles
VEHICLE_CLASSIFICATIONS = frozenset({5, 6, 7, 8, 9})  # bike, car, truck, motorcycle, other veh.

MAP_RES_M = 0.25  # the map raster the ground is looked up in
MAP_MARGIN_M = 80.0
MAX_MAP_CELLS = 60_000_000  # a huge network gets a coarser raster instead of the memory
LANE_WIDTH_M = 3.2  # SUMO's default where a lane gives none
MARKING_WIDTH_M = 0.15
DASH_M, GAP_M = 3.0, 6.0
NEAR_M = 0.2  # camera near plane
_STREAM = 0x5EED  # the surround cameras' own noise stream
_NOISE_SIGMA = 3.0
_GROUND_BGR = np.array(
    [(70, 110, 85), (90, 90, 95), (215, 215, 215), (90, 90, 95)], dtype=np.uint8
)  # by map class: verge, road, marking (vehicle never occurs in the map raster)
_SKY_BGR = (235, 200, 150)
_GLASS_BGR = (55, 45, 45)
_ANIMAL_BGR = (40, 80, 130)


def topic_of(name: str) -> str:
    """The CARLA bridge's topic prefix of a camera named `name`."""
    return f"/carla/ego_vehicle/rgb_surround_{name}"


def frame_id_of(name: str) -> str:
    return f"ego_vehicle/rgb_surround_{name}"


BEV_TRUTH_TOPIC = "/ground_truth/bev"
TF_STATIC_TOPIC = "/tf_static"


@dataclass(frozen=True)
class Pinhole:
    """One surround camera: yaw on the rig, intrinsics in pixels (90 deg horizontal FOV)."""

    name: str
    yaw_rad: float
    width: int = SURROUND_WIDTH
    height: int = SURROUND_HEIGHT
    height_m: float = SURROUND_HEIGHT_M

    @property
    def f_px(self) -> float:
        return self.width / 2.0

    @property
    def cx(self) -> float:
        return self.width / 2.0

    @property
    def cy(self) -> float:
        return self.height / 2.0


def surround_rig(width: int = SURROUND_WIDTH, height: int = SURROUND_HEIGHT) -> list[Pinhole]:
    return [Pinhole(n, math.radians(y), width, height) for n, y in SURROUND_CAMERAS]


# ---- the map raster ----


@dataclass(frozen=True)
class RoadRaster:
    """Map classes (OTHER / DRIVABLE / MARKING) on a north-up grid of the whole network."""

    classes: np.ndarray  # uint8 (rows, cols)
    x0_m: float  # map x of column 0's left edge
    y1_m: float  # map y of row 0's top edge
    res_m: float

    def ego_to_raster(self, frame: Frame) -> np.ndarray:
        """2x3 affine: ego (fwd_m, left_m, 1) -> raster (col, row)."""
        c, s = math.cos(frame.ego_yaw_rad), math.sin(frame.ego_yaw_rad)
        r = 1.0 / self.res_m
        return np.array(
            [
                [c * r, -s * r, (frame.ego_x_m - self.x0_m) * r],
                [-s * r, -c * r, (self.y1_m - frame.ego_y_m) * r],
            ]
        )


def _shape(text: str) -> np.ndarray:
    pts = []
    for pair in text.split():
        x, _, rest = pair.partition(",")
        pts.append((float(x), float(rest.split(",")[0])))
    return np.array(pts, dtype=np.float64).reshape(-1, 2)


def _offset(poly: np.ndarray, dist_m: float) -> np.ndarray:
    """The polyline moved `dist_m` to its right (negative: left)."""
    if len(poly) < 2:
        return poly
    d = np.diff(poly, axis=0)
    n = np.stack([d[:, 1], -d[:, 0]], axis=1)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
    vn = np.vstack([n[:1], (n[:-1] + n[1:]) / 2.0, n[-1:]])
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-9)
    out: np.ndarray = poly + dist_m * vn
    return out


def _dashes(poly: np.ndarray) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    for a, b in itertools.pairwise(poly):
        length = float(np.hypot(*(b - a)))
        t = 0.0
        while t < length:
            e = min(length, t + DASH_M)
            out.append(np.stack([a + (b - a) * t / length, a + (b - a) * e / length]))
            t += DASH_M + GAP_M
    return out


def read_road_raster(net: Path) -> RoadRaster:
    """Rasterise the network's lanes, junctions and lane markings."""
    try:
        root = ET.parse(net).getroot()
    except (OSError, ET.ParseError) as err:
        raise SimulationError(f"{net}: cannot read network ({err})") from err
    lanes: list[tuple[np.ndarray, float]] = []
    edges: list[list[tuple[np.ndarray, float]]] = []
    junctions: list[np.ndarray] = []
    try:
        for e in root.iter("edge"):
            mine = [
                (_shape(ln.get("shape", "")), float(ln.get("width", LANE_WIDTH_M)))
                for ln in e.iter("lane")
            ]
            lanes.extend(mine)
            if e.get("function", "") != "internal":
                edges.append(mine)
        for j in root.iter("junction"):
            if j.get("type", "") != "internal" and j.get("shape"):
                junctions.append(_shape(j.get("shape", "")))
    except ValueError as err:
        raise SimulationError(f"{net}: bad lane or junction shape ({err})") from err
    pts = [p for p, _ in lanes if len(p)] + [j for j in junctions if len(j)]
    if not pts:
        raise SimulationError(f"{net}: no lane shapes to draw the surround cameras' ground")
    allp = np.vstack(pts)
    x0, y0 = allp.min(axis=0) - MAP_MARGIN_M
    x1, y1 = allp.max(axis=0) + MAP_MARGIN_M
    res = MAP_RES_M
    while ((x1 - x0) / res) * ((y1 - y0) / res) > MAX_MAP_CELLS:
        res *= 2.0
    cols, rows = math.ceil((x1 - x0) / res), math.ceil((y1 - y0) / res)
    img = np.zeros((rows, cols), dtype=np.uint8)

    def px(p: np.ndarray) -> np.ndarray:
        out = np.stack([(p[:, 0] - x0) / res, (y1 - p[:, 1]) / res], axis=1)
        fixed: np.ndarray = np.round(out * 4).astype(np.int32)  # 2 fractional bits (shift=2)
        return fixed

    for shape in junctions:
        if len(shape) >= 3:
            cv2.fillPoly(img, [px(shape)], DRIVABLE, cv2.LINE_8, 2)
    for poly, width in lanes:
        for a, b in itertools.pairwise(poly):
            seg = np.stack([a, b])
            left, right = _offset(seg, -width / 2.0), _offset(seg, width / 2.0)
            quad = np.vstack([left, right[::-1]])
            cv2.fillConvexPoly(img, px(quad), DRIVABLE, cv2.LINE_8, 2)
    thick = max(1, round(MARKING_WIDTH_M / res))
    for mine in edges:
        if not mine or any(len(p) < 2 for p, _ in mine):
            continue
        # SUMO lists lanes right (index 0) to left; the outer borders are solid lines
        outer = [_offset(mine[0][0], mine[0][1] / 2.0), _offset(mine[-1][0], -mine[-1][1] / 2.0)]
        for line in outer:
            cv2.polylines(img, [px(line)], False, MARKING, thick, cv2.LINE_8, 2)
        for (pa, wa), (pb, _wb) in itertools.pairwise(mine):
            border = _offset(pa, -wa / 2.0) if len(pa) != len(pb) else (pa + pb) / 2.0
            for dash in _dashes(border):
                cv2.polylines(img, [px(dash)], False, MARKING, thick, cv2.LINE_8, 2)
    return RoadRaster(img, float(x0), float(y1), res)


# ---- ground truth ----


def _bev_to_ego() -> np.ndarray:
    """3x3: grid (col, row, 1) -> ego (fwd_m, left_m, 1) at the cell centre."""
    half, cell = BEV_RANGE_M / 2.0, BEV_CELL_M
    return np.array(
        [[0.0, -cell, half - cell / 2.0], [-cell, 0.0, half - cell / 2.0], [0.0, 0.0, 1.0]]
    )


def ego_frame(frame: Frame, o: SimObject) -> tuple[float, float, float]:
    """(fwd_m, left_m, yaw_rad) of an object relative to the ego."""
    c, s = math.cos(frame.ego_yaw_rad), math.sin(frame.ego_yaw_rad)
    dx, dy = o.x_m - frame.ego_x_m, o.y_m - frame.ego_y_m
    return c * dx + s * dy, -s * dx + c * dy, o.yaw_rad - frame.ego_yaw_rad


def footprint(fwd: float, left: float, yaw: float, length: float, width: float) -> np.ndarray:
    """The four corners (fwd_m, left_m) of a box in the ego frame."""
    c, s = math.cos(yaw), math.sin(yaw)
    hl, hw = length / 2.0, width / 2.0
    local = np.array([(hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw)])
    return np.stack(
        [fwd + c * local[:, 0] - s * local[:, 1], left + s * local[:, 0] + c * local[:, 1]], axis=1
    )


def is_vehicle(o: SimObject) -> bool:
    return o.classification in VEHICLE_CLASSIFICATIONS


def bev_truth(road: RoadRaster, frame: Frame) -> np.ndarray:
    """uint8 (BEV_CELLS, BEV_CELLS) class codes around the ego (see the module doc)."""
    to_raster = road.ego_to_raster(frame) @ _bev_to_ego()
    grid = cv2.warpAffine(
        road.classes,
        to_raster[:2],
        (BEV_CELLS, BEV_CELLS),
        flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=OTHER,
    )
    half = BEV_RANGE_M / 2.0
    for o in frame.objects:
        fwd, left, yaw = ego_frame(frame, o)
        corners = footprint(fwd, left, yaw, o.length_m, o.width_m)
        cells = np.stack([(half - corners[:, 1]) / BEV_CELL_M, (half - corners[:, 0]) / BEV_CELL_M])
        pts = np.round(cells.T * 4 - 2).astype(np.int32)  # cell centres sit at +0.5
        cv2.fillConvexPoly(grid, pts, VEHICLE if is_vehicle(o) else OTHER, cv2.LINE_8, 2)
    out: np.ndarray = grid
    return out


def encode_png(grid: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", grid)
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise SimulationError("bird's-eye ground truth: png encoding failed")
    return buf.tobytes()


# ---- the cameras ----


@dataclass(frozen=True)
class _Face:
    pts: np.ndarray  # (4, 3) ego frame (fwd, left, up)
    bgr: tuple[int, int, int]


def _cuboid(
    fwd: float,
    left: float,
    yaw: float,
    length: float,
    width: float,
    z0: float,
    z1: float,
    bgr: tuple[int, int, int],
) -> list[_Face]:
    base = footprint(fwd, left, yaw, length, width)
    lo = np.column_stack([base, np.full(4, z0)])
    hi = np.column_stack([base, np.full(4, z1)])
    faces = [_Face(hi, _shade(bgr, 1.15))]
    for i in range(4):
        j = (i + 1) % 4
        quad = np.stack([lo[i], lo[j], hi[j], hi[i]])
        faces.append(_Face(quad, _shade(bgr, 0.95 if i % 2 == 0 else 0.75)))
    return faces


def _shade(bgr: tuple[int, int, int], k: float) -> tuple[int, int, int]:
    b, g, r = (min(255, round(v * k)) for v in bgr)
    return b, g, r


def _body_colour(o: SimObject) -> tuple[int, int, int]:
    hue = (o.id * 47) % 180
    body = cv2.cvtColor(np.array([[[hue, 120, 170]]], dtype=np.uint8), cv2.COLOR_HSV2BGR)[0, 0]
    b, g, r = (int(v) for v in body)
    return b, g, r


def object_faces(frame: Frame, o: SimObject) -> list[_Face]:
    """The solids of one road user, as drawn: a vehicle or an animal (anything not a vehicle)."""
    fwd, left, yaw = ego_frame(frame, o)
    L, W, H = o.length_m, o.width_m, o.height_m
    if is_vehicle(o):
        body = _cuboid(fwd, left, yaw, L, W, 0.2, 0.6 * H, _body_colour(o))
        cabin = _cuboid(fwd, left, yaw, 0.55 * L, 0.85 * W, 0.6 * H, H, _GLASS_BGR)
        return body + cabin
    c, s = math.cos(yaw), math.sin(yaw)

    def at(dx: float, dy: float) -> tuple[float, float]:
        return fwd + c * dx - s * dy, left + s * dx + c * dy

    leg_top = 0.5 * H
    faces: list[_Face] = []
    for dx in (0.35 * L, -0.35 * L):
        for dy in (0.3 * W, -0.3 * W):
            fx, fy = at(dx, dy)
            faces += _cuboid(fx, fy, yaw, 0.1, 0.1, 0.0, leg_top, _shade(_ANIMAL_BGR, 0.7))
    faces += _cuboid(fwd, left, yaw, 0.8 * L, W, leg_top, 0.85 * H, _ANIMAL_BGR)
    hx, hy = at(0.45 * L, 0.0)
    faces += _cuboid(hx, hy, yaw, 0.3 * L, 0.6 * W, 0.75 * H, H, _shade(_ANIMAL_BGR, 0.85))
    return faces


def _clip_near(cam_pts: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman against the plane depth >= NEAR_M (column 0 is the depth)."""
    out = []
    n = len(cam_pts)
    for i in range(n):
        a, b = cam_pts[i], cam_pts[(i + 1) % n]
        ina, inb = a[0] >= NEAR_M, b[0] >= NEAR_M
        if ina:
            out.append(a)
        if ina != inb:
            t = (NEAR_M - a[0]) / (b[0] - a[0])
            out.append(a + t * (b - a))
    return np.array(out).reshape(-1, 3)


class SurroundRenderer:
    """Draws the six surround pictures and the bird's-eye truth of one run's frames."""

    def __init__(self, road: RoadRaster, seed: int, quality: int) -> None:
        self.road = road
        self.seed = seed
        self.quality = quality
        self.cameras = surround_rig()
        self._ground = [self._ground_rays(cam) for cam in self.cameras]

    def _ground_rays(self, cam: Pinhole) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per pixel: (fwd_m, left_m) of its ground point in the ego frame, and the sky mask."""
        u, v = np.meshgrid(
            np.arange(cam.width, dtype=np.float64) + 0.5,
            np.arange(cam.height, dtype=np.float64) + 0.5,
        )
        down = v - cam.cy
        sky = down <= 0.5
        depth = np.where(sky, 1.0, cam.f_px * cam.height_m / np.maximum(down, 0.5))
        side = -(u - cam.cx) * depth / cam.f_px
        c, s = math.cos(cam.yaw_rad), math.sin(cam.yaw_rad)
        return c * depth - s * side, s * depth + c * side, sky

    def render(self, k: int, frame: Frame) -> list[bytes]:
        """JPEG bytes of the six cameras at frame `k`, in SURROUND_CAMERAS order."""
        m = self.road.ego_to_raster(frame)
        faces = [(o, object_faces(frame, o)) for o in frame.objects]
        out = []
        for i, cam in enumerate(self.cameras):
            fwd, left, sky = self._ground[i]
            mapx = (m[0, 0] * fwd + m[0, 1] * left + m[0, 2]).astype(np.float32)
            mapy = (m[1, 0] * fwd + m[1, 1] * left + m[1, 2]).astype(np.float32)
            cls = cv2.remap(
                self.road.classes,
                mapx,
                mapy,
                cv2.INTER_NEAREST,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=OTHER,
            )
            img = _GROUND_BGR[cls.astype(np.intp)]
            img[sky] = _SKY_BGR
            self._draw_objects(img, cam, faces, frame)
            rng = np.random.default_rng((self.seed, k, i, _STREAM))
            noise = rng.normal(0.0, _NOISE_SIGMA, img.shape).astype(np.float32)
            img = np.clip(img.astype(np.float32) + noise, 0, 255).astype(np.uint8)
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
            if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
                raise SimulationError(f"surround camera {cam.name} frame {k}: jpeg failed")
            out.append(buf.tobytes())
        return out

    def _draw_objects(
        self,
        img: np.ndarray,
        cam: Pinhole,
        faces: Sequence[tuple[SimObject, list[_Face]]],
        frame: Frame,
    ) -> None:
        c, s = math.cos(cam.yaw_rad), math.sin(cam.yaw_rad)
        rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # ego -> camera axes
        cam_pos = np.array([0.0, 0.0, cam.height_m])
        order = []
        for o, fs in faces:
            fwd, left, _ = ego_frame(frame, o)
            depth = c * fwd + s * left
            if depth < -max(o.length_m, o.width_m):
                continue
            order.append((math.hypot(fwd, left), fs))
        order.sort(key=lambda t: -t[0])
        for _, fs in order:
            # a convex solid drawn far face first: the near faces cover the far ones
            by_depth = sorted(fs, key=lambda f: -float(np.linalg.norm(f.pts.mean(0) - cam_pos)))
            for face in by_depth:
                cam_pts = (face.pts - cam_pos) @ rot.T  # (depth, side, up)
                clipped = _clip_near(cam_pts)
                if len(clipped) < 3:
                    continue
                uv = np.stack(
                    [
                        cam.cx - cam.f_px * clipped[:, 1] / clipped[:, 0],
                        cam.cy - cam.f_px * clipped[:, 2] / clipped[:, 0],
                    ],
                    axis=1,
                )
                if (np.abs(uv) > 1e5).any():
                    continue
                pts = np.round(uv * 4).astype(np.int32)
                cv2.fillConvexPoly(img, pts, face.bgr, cv2.LINE_8, 2)


def render_surround(
    road: RoadRaster, frames: Sequence[Frame], seed: int, quality: int
) -> tuple[list[list[bytes]], list[bytes]]:
    """(six JPEGs per frame, one PNG of the bird's-eye truth per frame)."""
    r = SurroundRenderer(road, seed, quality)
    images = [r.render(k, f) for k, f in enumerate(frames)]
    truth = [encode_png(bev_truth(road, f)) for f in frames]
    return images, truth


# ---- the topics ----


def add_surround_topics(w: BagWriter, t0_ns: int) -> None:
    """Declare the rig's topics and write its latched ones (CameraInfo, /tf_static) at t0."""
    rig = surround_rig()
    for cam in rig:
        w.add_topic(f"{topic_of(cam.name)}/camera_info", Kind.CAMERA_INFO, latched=True)
        w.add_topic(f"{topic_of(cam.name)}/image/compressed", Kind.COMPRESSED_IMAGE)
    w.add_topic(TF_STATIC_TOPIC, Kind.TF, latched=True)
    w.add_topic(BEV_TRUTH_TOPIC, Kind.COMPRESSED_IMAGE)
    for cam in rig:
        info = CameraInfoRecord(
            cam.width, cam.height, cam.f_px, cam.cx, cam.cy, frame_id_of(cam.name)
        )
        w.write(f"{topic_of(cam.name)}/camera_info", t0_ns, info)
    transforms = tuple(
        TransformRecord("ego_vehicle", frame_id_of(c.name), 0.0, 0.0, c.height_m, c.yaw_rad)
        for c in rig
    )
    w.write(TF_STATIC_TOPIC, t0_ns, TfRecord(transforms))


def write_surround_frame(w: BagWriter, stamp_ns: int, jpegs: list[bytes], truth: bytes) -> None:
    for (name, _yaw), data in zip(SURROUND_CAMERAS, jpegs, strict=True):
        w.write(
            f"{topic_of(name)}/image/compressed",
            stamp_ns,
            CompressedImageRecord(data, frame_id=frame_id_of(name)),
        )
    w.write(BEV_TRUTH_TOPIC, stamp_ns, CompressedImageRecord(truth, "png", "ego_vehicle"))
