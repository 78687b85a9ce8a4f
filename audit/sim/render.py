"""A cheap front-camera picture of the simulated scene (OpenCV), degraded by the weather.

Pinhole camera 1.5 m above the ego's centre, looking along its heading, 90 deg horizontal field
of view. It draws sky, ground, the road ahead (straight, from the ego's lane count), the road
users ahead as shaded boxes and the next traffic-light head with its lit lamp. Light heads are
drawn three times their physical size so a 256-px-wide image still shows the lamp at 60 m
(a CARLA camera at this width has the same problem; this keeps the offline classifier's task
about colour under weather, not about sub-pixel blobs).

Weather is meant to make a classifier trained on clear pictures err often: rain (streaks,
blur, road reflections, red pushed toward orange), fog (contrast loss with distance, lamps
whitened), night (darkness, glare around lamps and headlights, sensor noise, sodium tint).
`noise` is clear weather under strong Gaussian sensor noise (the paper's noise setting).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from audit.errors import SimulationError
from audit.sim.config import Weather
from audit.sim.world import GREEN, RED, YELLOW, Frame, LightGroup

CAM_HEIGHT_M = 1.5
HEAD_SCALE = 3.0  # light heads drawn larger than life (see module doc)
MAX_DEPTH_M = 120.0
# `noise`: the paper's uncertainty experiment applied noise to the light detector's input;
# here per-pixel Gaussian sensor noise on the clear picture, in grey levels (before JPEG)
NOISE_SIGMA = 60.0
_LAMP_BGR = {RED: (40, 40, 255), YELLOW: (30, 200, 255), GREEN: (90, 255, 60)}
_DIM_BGR = (40, 40, 40)


@dataclass(frozen=True)
class Camera:
    width: int
    height: int

    @property
    def f_px(self) -> float:
        return self.width / 2.0  # 90 deg horizontal field of view

    @property
    def cx(self) -> float:
        return self.width / 2.0

    @property
    def cy(self) -> float:
        return self.height * 0.45

    def project(self, fwd_m: float, left_m: float, up_m: float) -> tuple[int, int]:
        u = self.cx - self.f_px * left_m / fwd_m
        v = self.cy - self.f_px * (up_m - CAM_HEIGHT_M) / fwd_m
        return round(u), round(v)


class Renderer:
    """Renders frames for one run; all randomness comes from (seed, frame index)."""

    def __init__(self, width: int, height: int, weather: str, seed: int, quality: int) -> None:
        self.cam = Camera(width, height)
        self.weather = Weather(weather)
        self.seed = seed
        self.quality = quality
        self.lights = {}  # type: dict[int, LightGroup]
        self._background = self._make_background()

    def set_lights(self, lights: list[LightGroup]) -> None:
        self.lights = {g.id: g for g in lights}

    def _make_background(self) -> np.ndarray:
        h, w = self.cam.height, self.cam.width
        img = np.empty((h, w, 3), dtype=np.uint8)
        horizon = int(self.cam.cy)
        sky = {
            Weather.CLEAR: (235, 200, 150),
            Weather.RAIN: (150, 145, 140),
            Weather.FOG: (200, 200, 200),
            Weather.NIGHT: (60, 30, 20),
            Weather.NOISE: (235, 200, 150),
        }[self.weather]
        ramp = np.linspace(0.8, 1.0, horizon)[:, None, None]
        img[:horizon] = (ramp * np.array(sky)[None, None, :]).astype(np.uint8)
        img[horizon:] = (70, 110, 85)  # grass verge
        return img

    def render(self, k: int, frame: Frame, lanes: int) -> bytes:
        """JPEG bytes of frame `k`."""
        img = self._background.copy()
        self._draw_road(img, lanes)
        for item in self._scene_items(frame):
            item(img)
        img = self._weather(img, k)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
            raise SimulationError(f"camera frame {k}: jpeg encoding failed")
        return buf.tobytes()

    def _draw_road(self, img: np.ndarray, lanes: int) -> None:
        lane_w = 3.2
        right_m, left_m = -(lane_w / 2.0), (lanes - 0.5) * lane_w  # ego drives in the right lane
        near, far = 2.0, MAX_DEPTH_M
        poly = np.array(
            [
                self.cam.project(near, left_m + 1.0, 0.0),
                self.cam.project(far, left_m + 1.0, 0.0),
                self.cam.project(far, right_m - 1.0, 0.0),
                self.cam.project(near, right_m - 1.0, 0.0),
            ],
            dtype=np.int32,
        )
        cv2.fillConvexPoly(img, poly, (90, 90, 95))
        for i in range(1, lanes * 2):
            y_m = right_m + i * lane_w / 2.0
            if i % 2 == 0:
                continue
            for d in range(3, 60, 6):
                a = self.cam.project(float(d), y_m, 0.0)
                b = self.cam.project(float(d + 3), y_m, 0.0)
                cv2.line(img, a, b, (220, 220, 220), 1)

    def _scene_items(self, frame: Frame) -> list[_Draw]:
        """Drawables far to near (painter's order)."""
        items: list[tuple[float, _Draw]] = []
        c, s = math.cos(frame.ego_yaw_rad), math.sin(frame.ego_yaw_rad)
        for o in frame.objects:
            dx, dy = o.x_m - frame.ego_x_m, o.y_m - frame.ego_y_m
            fwd, left = c * dx + s * dy, -s * dx + c * dy
            if fwd < 3.0 or abs(left) > fwd * 1.2:
                continue
            rel = o.yaw_rad - frame.ego_yaw_rad
            seen_w = abs(o.width_m * math.cos(rel)) + abs(o.length_m * math.sin(rel))
            items.append((fwd, _Box(self.cam, fwd, left, seen_w, o.height_m, o.id)))
        if frame.view_light is not None:
            light_id, state, _dist = frame.view_light
            g = self.lights.get(light_id)
            if g is not None:
                dx, dy = g.x_m - frame.ego_x_m, g.y_m - frame.ego_y_m
                fwd, left = c * dx + s * dy, -s * dx + c * dy
                if fwd > 4.0 and abs(left) < fwd * 1.2:
                    items.append((fwd, _Head(self.cam, fwd, left, g.z_m, state)))
        items.sort(key=lambda t: -t[0])
        return [d for _, d in items]

    def _weather(self, img: np.ndarray, k: int) -> np.ndarray:
        rng = np.random.default_rng((self.seed, k))
        w = self.weather
        if w is Weather.CLEAR:
            return _noise(img, rng, 3.0)
        if w is Weather.RAIN:
            return _rain(img, rng)
        if w is Weather.FOG:
            return _fog(img, rng, self.cam)
        if w is Weather.NOISE:
            return _noise(img, rng, NOISE_SIGMA)
        return _night(img, rng)


class _Draw:
    def __call__(self, img: np.ndarray) -> None:  # pragma: no cover - interface
        raise NotImplementedError


class _Box(_Draw):
    def __init__(
        self, cam: Camera, fwd: float, left: float, w_m: float, h_m: float, ident: int
    ) -> None:
        self.cam, self.fwd, self.left, self.w, self.h, self.ident = cam, fwd, left, w_m, h_m, ident

    def __call__(self, img: np.ndarray) -> None:
        x0, y0 = self.cam.project(self.fwd, self.left + self.w / 2, self.h)
        x1, y1 = self.cam.project(self.fwd, self.left - self.w / 2, 0.0)
        hue = (self.ident * 47) % 180
        body = cv2.cvtColor(np.array([[[hue, 120, 170]]], dtype=np.uint8), cv2.COLOR_HSV2BGR)[0, 0]
        colour = tuple(int(v) for v in body)
        cv2.rectangle(img, (x0, y0), (x1, y1), colour, -1)
        # rear window and tail lights make a box read as a car
        wy = y0 + (y1 - y0) // 4
        cv2.rectangle(img, (x0 + 1, y0 + 1), (x1 - 1, wy), (50, 40, 40), -1)
        ty = y0 + (y1 - y0) * 2 // 3
        tw = max(1, (x1 - x0) // 6)
        cv2.rectangle(img, (x0, ty), (x0 + tw, ty + max(1, tw // 2)), (20, 20, 150), -1)
        cv2.rectangle(img, (x1 - tw, ty), (x1, ty + max(1, tw // 2)), (20, 20, 150), -1)


class _Head(_Draw):
    def __init__(self, cam: Camera, fwd: float, left: float, z_m: float, state: int) -> None:
        self.cam, self.fwd, self.left, self.z, self.state = cam, fwd, left, z_m, state

    def __call__(self, img: np.ndarray) -> None:
        cam, f, left = self.cam, self.fwd, self.left
        half_w = 0.2 * HEAD_SCALE
        top, bottom = self.z + 0.55 * HEAD_SCALE, self.z - 0.55 * HEAD_SCALE
        px, py_top = cam.project(f, left, top)
        _, py_bottom = cam.project(f, left, bottom)
        _, ground = cam.project(f, left, 0.0)
        hw = max(2, round(cam.f_px * half_w / f))
        cv2.line(img, (px, py_bottom), (px, ground), (60, 60, 60), max(1, hw // 3))
        cv2.rectangle(img, (px - hw, py_top), (px + hw, py_bottom), (25, 25, 25), -1)
        cell = max(1.0, (py_bottom - py_top) / 3.0)
        radius = max(1, round(min(hw * 0.8, cell * 0.4)))
        for slot, lamp in enumerate((RED, YELLOW, GREEN)):
            cy = round(py_top + cell * (slot + 0.5))
            colour = _LAMP_BGR[lamp] if lamp == self.state else _DIM_BGR
            cv2.circle(img, (px, cy), radius, colour, -1)


def _noise(img: np.ndarray, rng: np.random.Generator, sigma: float) -> np.ndarray:
    noise = rng.normal(0.0, sigma, img.shape).astype(np.float32)
    out: np.ndarray = np.clip(img.astype(np.float32) + noise, 0, 255).astype(np.uint8)
    return out


def _hue_shift_red(img: np.ndarray, amount: float) -> np.ndarray:
    """Push reds toward orange: green channel picks up a share of red (BGR order)."""
    out = img.astype(np.float32)
    b, g, r = out[..., 0], out[..., 1], out[..., 2]
    reddish = (r > g + 40.0) & (r > b + 40.0)
    g[reddish] = np.minimum(255.0, g[reddish] + amount * r[reddish])
    return out.astype(np.uint8)


def _rain(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    h, w = img.shape[:2]
    horizon = int(h * 0.45)
    # wet road: the upper half mirrored onto the road, smeared vertically
    mirror = cv2.flip(img[max(0, 2 * horizon - h) : horizon], 0)
    mirror = cv2.blur(mirror, (3, 15))
    mh = min(mirror.shape[0], h - horizon)
    road = img[horizon : horizon + mh]
    road[:] = cv2.addWeighted(road, 0.65, mirror[:mh], 0.35, 0)
    # water on the windshield: lit lamps smear into vertical streaks over the whole head,
    # and red reads as orange or amber
    lamps = np.zeros_like(img)
    lit = img.max(axis=2).astype(np.int16) - img.min(axis=2) > 120
    lamps[lit] = img[lit]
    k = int(rng.integers(11, 27)) | 1
    smear = cv2.GaussianBlur(cv2.blur(lamps, (1, k)), (3, 3), 0)
    img = cv2.addWeighted(img, 1.0, smear, float(rng.uniform(1.5, 2.6)), 0)
    img = _hue_shift_red(img, float(rng.uniform(0.45, 1.0)))
    streaks = np.zeros_like(img)
    for _ in range(int(rng.integers(60, 120))):
        x, y = int(rng.integers(w)), int(rng.integers(h))
        length = int(rng.integers(6, 16))
        cv2.line(streaks, (x, y), (x - length // 4, y + length), (200, 200, 200), 1)
    img = cv2.addWeighted(img, 1.0, streaks, 0.5, 0)
    img = cv2.GaussianBlur(img, (5, 5), float(rng.uniform(0.8, 1.8)))
    return _noise(cv2.convertScaleAbs(img, alpha=0.8, beta=10), rng, 6.0)


def _fog(img: np.ndarray, rng: np.random.Generator, cam: Camera) -> np.ndarray:
    h, _w = img.shape[:2]
    # rows near the horizon are far away: they lose most contrast
    rows = np.arange(h, dtype=np.float32)
    dist = np.abs(rows - cam.cy) / max(1.0, h - cam.cy)
    alpha = np.clip(0.85 - 0.55 * dist, 0.3, 0.9) * float(rng.uniform(0.85, 1.05))
    fog = np.full_like(img, 205, dtype=np.float32)
    out = img.astype(np.float32) * (1 - alpha[:, None, None]) + fog * alpha[:, None, None]
    out = cv2.GaussianBlur(out.astype(np.uint8), (5, 5), 1.5)
    return _noise(out, rng, 4.0)


def _night(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    bright = img.max(axis=2) > 200  # lamps and tail lights before darkening
    dark = (img.astype(np.float32) * float(rng.uniform(0.18, 0.3))).astype(np.uint8)
    glow = np.zeros_like(img)
    glow[bright] = img[bright]
    glow = cv2.GaussianBlur(glow, (0, 0), float(rng.uniform(2.5, 5.0)))
    out = cv2.addWeighted(dark, 1.0, glow, 1.6, 0)
    out[bright] = np.maximum(out[bright], (img[bright] * 0.9).astype(np.uint8))
    # sodium street lighting: orange cast, reds drift toward orange
    tint = np.array([0.7, 1.0, 1.35], dtype=np.float32)
    out = np.clip(out.astype(np.float32) * tint, 0, 255).astype(np.uint8)
    out = _hue_shift_red(out, float(rng.uniform(0.2, 0.5)))
    return _noise(out, rng, 10.0)
