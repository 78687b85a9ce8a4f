"""Small bird's-eye pictures of a finding's scene, drawn with OpenCV (north up, ego centred)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from reports.errors import ReportError
from reports.model import BoxKind, Scene

SIZE_PX = 480
_MARGIN_PX = 10

# BGR colours
Colour = tuple[int, int, int]
_BACKGROUND = (245, 245, 245)
_JUNCTION = (200, 200, 200)
_JUNCTION_EDGE = (150, 150, 150)
_EGO = (200, 90, 20)
_STOP_LINE = (30, 30, 220)
_REGION = (0, 140, 255)
_HIGHLIGHT = (0, 215, 255)
_TEXT = (40, 40, 40)
KIND_COLOURS: dict[BoxKind, tuple[int, int, int]] = {
    BoxKind.VEHICLE: (90, 90, 90),
    BoxKind.PEDESTRIAN: (60, 160, 60),
    BoxKind.OTHER: (20, 100, 160),  # brown
    BoxKind.CLAIMED: (180, 130, 40),
    BoxKind.MISSING: (200, 40, 200),  # magenta: apart from the red stop line
}


class _View:
    """Map metres to pixels: ego at the centre, x east to the right, y north up."""

    def __init__(self, scene: Scene, size_px: int) -> None:
        self.cx_m = scene.ego_x_m
        self.cy_m = scene.ego_y_m
        self.size_px = size_px
        self.px_per_m = size_px / (2.0 * max(scene.view_half_m, 1.0))

    def px(self, xy_m: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
        u = (xy[:, 0] - self.cx_m) * self.px_per_m + self.size_px / 2.0
        v = self.size_px / 2.0 - (xy[:, 1] - self.cy_m) * self.px_per_m
        return np.round(np.stack([u, v], axis=1)).astype(np.int32)


def box_corners_m(
    x_m: float, y_m: float, yaw_rad: float, length_m: float, width_m: float
) -> np.ndarray:
    """The (4, 2) corners of an oriented box, front-left first, counter-clockwise."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    half = (
        np.array(
            [[length_m, width_m], [-length_m, width_m], [-length_m, -width_m], [length_m, -width_m]]
        )
        / 2.0
    )
    rot = np.array([[c, -s], [s, c]])
    return np.asarray(half @ rot.T + np.array([x_m, y_m]))


def _nice_scale_m(view_half_m: float) -> float:
    """The largest 1-2-5 step not longer than a fifth of the view."""
    target = 2.0 * view_half_m / 5.0
    exp = math.floor(math.log10(max(target, 1e-6)))
    best = 10.0**exp
    for step in (1.0, 2.0, 5.0, 10.0):
        if step * 10.0**exp <= target:
            best = step * 10.0**exp
    return best


def _draw_legend(img: np.ndarray, kinds: list[BoxKind], extra: list[tuple[str, Colour]]) -> None:
    entries = [("ego", _EGO)] + [(k.value, KIND_COLOURS[k]) for k in kinds] + extra
    y = _MARGIN_PX + 8
    for label, colour in entries:
        cv2.rectangle(img, (_MARGIN_PX, y - 7), (_MARGIN_PX + 14, y + 5), colour, -1)
        cv2.putText(
            img,
            label,
            (_MARGIN_PX + 20, y + 4),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            _TEXT,
            1,
            cv2.LINE_AA,
        )
        y += 16


def _draw_scale_bar(img: np.ndarray, view: _View, view_half_m: float) -> None:
    length_m = _nice_scale_m(view_half_m)
    length_px = round(length_m * view.px_per_m)
    y = view.size_px - _MARGIN_PX - 4
    x0 = _MARGIN_PX
    cv2.line(img, (x0, y), (x0 + length_px, y), _TEXT, 2)
    for x in (x0, x0 + length_px):
        cv2.line(img, (x, y - 4), (x, y + 2), _TEXT, 2)
    label = f"{length_m:g} m"
    cv2.putText(img, label, (x0, y - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4, _TEXT, 1, cv2.LINE_AA)


def render_scene(scene: Scene, size_px: int = SIZE_PX) -> np.ndarray:
    """The picture as a uint8 BGR array of shape (size_px, size_px, 3)."""
    img = np.full((size_px, size_px, 3), _BACKGROUND, dtype=np.uint8)
    view = _View(scene, size_px)
    for poly in scene.junctions:
        pts = view.px(poly)
        if len(pts) >= 3:
            cv2.fillPoly(img, [pts], _JUNCTION)
            cv2.polylines(img, [pts], True, _JUNCTION_EDGE, 1, cv2.LINE_AA)
    extra: list[tuple[str, Colour]] = []
    if scene.region is not None:
        cv2.polylines(img, [view.px(scene.region)], True, _REGION, 2, cv2.LINE_AA)
        extra.append(("search region", _REGION))
    if scene.stop_line is not None:
        a, b = view.px(np.array(scene.stop_line))
        cv2.line(img, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), _STOP_LINE, 3)
        extra.append(("stop line", _STOP_LINE))
    kinds: list[BoxKind] = []
    for box in scene.boxes:
        corners = view.px(box_corners_m(box.x_m, box.y_m, box.yaw_rad, box.length_m, box.width_m))
        colour = KIND_COLOURS[BoxKind(box.kind)]
        cv2.fillPoly(img, [corners], colour)
        if box.highlighted:
            cv2.polylines(img, [corners], True, _HIGHLIGHT, 3, cv2.LINE_AA)
        if box.kind not in kinds:
            kinds.append(BoxKind(box.kind))
    if any(b.highlighted for b in scene.boxes):
        extra.append(("witness", _HIGHLIGHT))
    ego = box_corners_m(
        scene.ego_x_m, scene.ego_y_m, scene.ego_yaw_rad, scene.ego_length_m, scene.ego_width_m
    )
    cv2.fillPoly(img, [view.px(ego)], _EGO)
    tip_m = np.array(
        [
            scene.ego_x_m + scene.ego_length_m * math.cos(scene.ego_yaw_rad),
            scene.ego_y_m + scene.ego_length_m * math.sin(scene.ego_yaw_rad),
        ]
    )
    (cx, cy), (tx, ty) = view.px(np.array([[scene.ego_x_m, scene.ego_y_m], tip_m]))
    cv2.arrowedLine(img, (int(cx), int(cy)), (int(tx), int(ty)), _EGO, 2, cv2.LINE_AA)
    _draw_legend(img, kinds, extra)
    _draw_scale_bar(img, view, scene.view_half_m)
    return img


def write_scene_png(path: Path, scene: Scene, size_px: int = SIZE_PX) -> None:
    ok, data = cv2.imencode(".png", render_scene(scene, size_px))
    if not ok:
        raise ReportError(f"{path}: PNG encoding failed")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data.tobytes())
    except OSError as err:
        raise ReportError(f"{path}: cannot write ({err})") from err
