"""Bird's-eye pictures of a finding's scene, drawn with OpenCV (north up).

A picture shows the frame that carries the finding's contradiction (audit.scenes.key_frame),
with a caption (the finding, the frame and its time into the log, claimed against inferred,
why that frame), the road users' paths around it as the roads, each box's recent trail and
heading, witnesses and cluster members outlined, animals and obstacles drawn as what they
are, and the estimated obstacle marked. Only ASCII reaches the picture (Hershey fonts)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from datalog.findings import Finding
from reports.errors import ReportError
from reports.model import BoxKind, BoxRole, Scene, SceneBox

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
_HIGHLIGHT = (0, 215, 255)  # witness: gold
_MEMBER = (230, 160, 0)  # cluster member: blue
_TEXT = (40, 40, 40)
_TRAFFIC = (222, 222, 222)
_OBSTACLE_MARK = (200, 40, 200)
_CAPTION_BG = (255, 255, 255)
_LINE_PX = 16
ROLE_COLOURS: dict[BoxRole, Colour] = {BoxRole.WITNESS: _HIGHLIGHT, BoxRole.MEMBER: _MEMBER}
KIND_COLOURS: dict[BoxKind, tuple[int, int, int]] = {
    BoxKind.VEHICLE: (90, 90, 90),
    BoxKind.PEDESTRIAN: (60, 160, 60),
    BoxKind.OTHER: (20, 100, 160),  # brown
    BoxKind.CLAIMED: (180, 130, 40),
    BoxKind.MISSING: (200, 40, 200),  # magenta: apart from the red stop line
    BoxKind.ANIMAL: (0, 110, 230),  # orange disc, labelled
    BoxKind.OBSTACLE: (30, 30, 30),  # black box with a cross, labelled
}
KIND_LABELS: dict[BoxKind, str] = {
    BoxKind.ANIMAL: "animal",
    BoxKind.OBSTACLE: "obstacle",
    BoxKind.PEDESTRIAN: "pedestrian",
}


class _View:
    """Map metres to pixels: ego at the centre, x east to the right, y north up."""

    def __init__(self, scene: Scene, size_px: int) -> None:
        self.cx_m, self.cy_m = scene.centre_xy or (scene.ego_x_m, scene.ego_y_m)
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


def ascii_text(text: str) -> str:
    """`text` as the picture can show it: printable ASCII, anything else as "?"."""
    return "".join(c if 32 <= ord(c) < 127 else "?" for c in text)


def scene_caption(index: int, finding: Finding, scene: Scene) -> list[str]:
    """The caption lines of finding `index`'s picture (or clip frame) at `scene.frame`."""
    lines = [f"finding {index}: {finding.rule_id} on {finding.source}"]
    when = f"frame {scene.frame}"
    if scene.time_s is not None:
        when += f", {scene.time_s:.1f} s into the log"
    if finding.first_frame <= scene.frame <= finding.last_frame:
        claim = f"claimed {finding.claimed}, inferred {finding.inferred}"
    else:
        side = "before" if scene.frame < finding.first_frame else "after"
        claim = f"{side} the finding (frames {finding.first_frame}-{finding.last_frame})"
    lines.append(f"{when}: {claim}")
    where = []
    if finding.light_id:
        where.append(f"light {finding.light_id}")
    if scene.obstacle_xy is not None:
        ox, oy = scene.obstacle_xy
        dist = math.hypot(ox - scene.ego_x_m, oy - scene.ego_y_m)
        where.append(f"estimated obstacle at x {ox:.0f} m, y {oy:.0f} m, {dist:.0f} m from the ego")
    if where:
        lines.append("; ".join(where))
    if scene.why:
        lines.append(f"shown: {scene.why}")
    return lines


def _put(
    img: np.ndarray, text: str, org: tuple[int, int], colour: Colour = _TEXT, scale: float = 0.4
) -> None:
    cv2.putText(img, ascii_text(text), org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def _fit(text: str, width_px: int, scale: float = 0.4) -> str:
    text = ascii_text(text)
    while text and cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0] > width_px:
        text = text[:-4] + "..." if len(text) > 4 else ""
    return text


def _wrap(lines: list[str] | tuple[str, ...], width_px: int, scale: float = 0.4) -> list[str]:
    """Caption lines broken at spaces to fit `width_px` (a word too long is cut)."""
    out: list[str] = []
    for line in lines:
        words, current = ascii_text(line).split(" "), ""
        for word in words:
            trial = f"{current} {word}" if current else word
            if (
                current
                and cv2.getTextSize(trial, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0] > width_px
            ):
                out.append(current)
                current = "  " + word
            else:
                current = trial
        out.append(_fit(current, width_px, scale))
    return out


def _draw_legend(img: np.ndarray, entries: list[tuple[str, Colour]]) -> None:
    width = max(
        cv2.getTextSize(ascii_text(t), cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)[0][0] for t, _ in entries
    )
    panel = img[
        _MARGIN_PX - 4 : _MARGIN_PX + 14 * len(entries) + 2,
        _MARGIN_PX - 4 : _MARGIN_PX + width + 26,
    ]
    panel[:] = (0.35 * panel + 0.65 * 255).astype(np.uint8)  # a light panel under the legend
    y = _MARGIN_PX + 8
    for label, colour in entries:
        cv2.rectangle(img, (_MARGIN_PX, y - 7), (_MARGIN_PX + 14, y + 5), colour, -1)
        _put(img, label, (_MARGIN_PX + 20, y + 4))
        y += 14


def _draw_scale_bar(img: np.ndarray, view: _View, view_half_m: float) -> None:
    length_m = _nice_scale_m(view_half_m)
    length_px = round(length_m * view.px_per_m)
    y = view.size_px - _MARGIN_PX - 4
    x0 = _MARGIN_PX
    cv2.line(img, (x0, y), (x0 + length_px, y), _TEXT, 2)
    for x in (x0, x0 + length_px):
        cv2.line(img, (x, y - 4), (x, y + 2), _TEXT, 2)
    _put(img, f"{length_m:g} m", (x0, y - 8))


def _pt(p: np.ndarray) -> tuple[int, int]:
    return int(p[0]), int(p[1])


def _lighter(colour: Colour, share: float = 0.55) -> Colour:
    return tuple(int(c + (255 - c) * share) for c in colour)  # type: ignore[return-value]


def _draw_traffic(img: np.ndarray, view: _View, traffic: np.ndarray | None) -> bool:
    if traffic is None or len(traffic) == 0:
        return False
    uv = view.px(traffic)
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < view.size_px) & (uv[:, 1] >= 0) & (uv[:, 1] < view.size_px)
    # thousands of dots: stamped with numpy (a disc of offsets), not a cv2.circle call each
    r = max(1, round(view.px_per_m * 1.2))
    dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
    disc = dx**2 + dy**2 <= r * r
    pts = np.unique(uv[ok], axis=0)
    us = (pts[:, 0:1] + dx[disc][None, :]).ravel()
    vs = (pts[:, 1:2] + dy[disc][None, :]).ravel()
    inside = (us >= 0) & (us < view.size_px) & (vs >= 0) & (vs < view.size_px)
    img[vs[inside], us[inside]] = _TRAFFIC
    return bool(ok.any())


def _heading(
    img: np.ndarray,
    view: _View,
    x: float,
    y: float,
    yaw: float,
    length_m: float,
    colour: Colour,
    min_px: float = 9.0,
) -> None:
    reach_m = max(length_m * 0.9, min_px / view.px_per_m)
    a, b = view.px(np.array([[x, y], [x + reach_m * math.cos(yaw), y + reach_m * math.sin(yaw)]]))
    cv2.arrowedLine(img, _pt(a), _pt(b), colour, 1, cv2.LINE_AA, tipLength=0.35)


def _draw_box(img: np.ndarray, view: _View, box: SceneBox, tag_standing: bool = False) -> None:
    kind = BoxKind(box.kind)
    colour = KIND_COLOURS[kind]
    if len(box.trail) >= 2:
        cv2.polylines(img, [view.px(np.array(box.trail))], False, _lighter(colour), 2, cv2.LINE_AA)
    centre = view.px(np.array([box.x_m, box.y_m]))[0]
    role = box.shown_role
    if kind in (BoxKind.ANIMAL, BoxKind.PEDESTRIAN):
        radius = max(
            4 if kind == BoxKind.PEDESTRIAN else 6, round(box.length_m * view.px_per_m / 2)
        )
        cv2.circle(img, _pt(centre), radius, colour, -1, cv2.LINE_AA)
        cv2.circle(img, _pt(centre), radius, _TEXT, 1, cv2.LINE_AA)
        outline_r = radius + 3
        if role != BoxRole.NONE:
            cv2.circle(img, _pt(centre), outline_r, ROLE_COLOURS[role], 2, cv2.LINE_AA)
    else:
        length = max(box.length_m, 5.0 / view.px_per_m)
        width = max(box.width_m, 3.0 / view.px_per_m)
        corners = view.px(box_corners_m(box.x_m, box.y_m, box.yaw_rad, length, width))
        cv2.fillPoly(img, [corners], colour)
        if kind == BoxKind.OBSTACLE:
            cv2.line(img, _pt(corners[0]), _pt(corners[2]), (255, 255, 255), 1)
            cv2.line(img, _pt(corners[1]), _pt(corners[3]), (255, 255, 255), 1)
        if role != BoxRole.NONE:
            cv2.polylines(
                img,
                [corners],
                True,
                ROLE_COLOURS[role],
                3 if role == BoxRole.WITNESS else 2,
                cv2.LINE_AA,
            )
    if kind not in (BoxKind.ANIMAL, BoxKind.OBSTACLE):
        _heading(img, view, box.x_m, box.y_m, box.yaw_rad, box.length_m, _TEXT)
    label = KIND_LABELS.get(kind, "")
    standing = tag_standing and kind == BoxKind.VEHICLE and box.speed_mps < 0.5
    if standing:
        label = "stopped"
    if role != BoxRole.NONE:
        label = f"{label} {box.track_id}".strip()
    if kind in (BoxKind.ANIMAL, BoxKind.OBSTACLE) or role != BoxRole.NONE or standing:
        _put(img, label, (int(centre[0]) + 8, int(centre[1]) - 8), _TEXT, 0.35)


def _draw_obstacle_mark(img: np.ndarray, view: _View, xy: tuple[float, float]) -> None:
    ((u, v),) = view.px(np.array(xy))
    cv2.circle(img, (int(u), int(v)), 10, _OBSTACLE_MARK, 2, cv2.LINE_AA)
    cv2.line(img, (int(u) - 7, int(v) - 7), (int(u) + 7, int(v) + 7), _OBSTACLE_MARK, 2)
    cv2.line(img, (int(u) - 7, int(v) + 7), (int(u) + 7, int(v) - 7), _OBSTACLE_MARK, 2)


def render_map(scene: Scene, size_px: int = SIZE_PX) -> np.ndarray:
    """The bird's-eye map alone as a uint8 BGR array of shape (size_px, size_px, 3)."""
    img = np.full((size_px, size_px, 3), _BACKGROUND, dtype=np.uint8)
    view = _View(scene, size_px)
    legend: list[tuple[str, Colour]] = [("ego", _EGO)]
    if _draw_traffic(img, view, scene.traffic):
        legend.append(("road users' paths (+-10 s)", _TRAFFIC))
    for poly in scene.junctions:
        pts = view.px(poly)
        if len(pts) >= 3:
            cv2.fillPoly(img, [pts], _JUNCTION)
            cv2.polylines(img, [pts], True, _JUNCTION_EDGE, 1, cv2.LINE_AA)
    if scene.region is not None:
        cv2.polylines(img, [view.px(scene.region)], True, _REGION, 2, cv2.LINE_AA)
        legend.append(("search region", _REGION))
    if scene.stop_line is not None:
        a, b = view.px(np.array(scene.stop_line))
        cv2.line(img, _pt(a), _pt(b), _STOP_LINE, 3)
        legend.append(("stop line", _STOP_LINE))
    kinds: list[BoxKind] = []
    shown = []
    for box in scene.boxes:
        _draw_box(img, view, box, tag_standing=scene.obstacle_xy is not None)
        (u, v) = view.px(np.array([box.x_m, box.y_m]))[0]
        if 0 <= u < size_px and 0 <= v < size_px:  # the legend names what is in view
            shown.append(box)
            if box.kind not in kinds:
                kinds.append(BoxKind(box.kind))
    legend += [(k.value, KIND_COLOURS[k]) for k in kinds]
    roles = {b.shown_role for b in shown} - {BoxRole.NONE}
    legend += [(r.value, ROLE_COLOURS[r]) for r in (BoxRole.WITNESS, BoxRole.MEMBER) if r in roles]
    if scene.obstacle_xy is not None:
        _draw_obstacle_mark(img, view, scene.obstacle_xy)
        legend.append(("estimated obstacle", _OBSTACLE_MARK))
    if len(scene.ego_trail) >= 2:
        cv2.polylines(
            img, [view.px(np.array(scene.ego_trail))], False, _lighter(_EGO), 2, cv2.LINE_AA
        )
    ego = box_corners_m(
        scene.ego_x_m, scene.ego_y_m, scene.ego_yaw_rad, scene.ego_length_m, scene.ego_width_m
    )
    cv2.fillPoly(img, [view.px(ego)], _EGO)
    _heading(
        img,
        view,
        scene.ego_x_m,
        scene.ego_y_m,
        scene.ego_yaw_rad,
        scene.ego_length_m * 1.3,
        _EGO,
        min_px=14.0,
    )
    if any(len(b.trail) >= 2 for b in shown) or len(scene.ego_trail) >= 2:
        legend.append(("trail: last 3 s, arrow: heading", _lighter(_TEXT)))
    _draw_legend(img, legend)
    _draw_scale_bar(img, view, scene.view_half_m)
    return img


def render_scene(
    scene: Scene, size_px: int = SIZE_PX, caption: list[str] | tuple[str, ...] = ()
) -> np.ndarray:
    """The picture as a uint8 BGR array: the map, under a band with the caption lines when
    there are any (shape (band + size_px, size_px, 3); (size_px, size_px, 3) without)."""
    img = render_map(scene, size_px)
    if not caption:
        return img
    lines = _wrap(caption, size_px - 2 * _MARGIN_PX)
    band = np.full((8 + _LINE_PX * len(lines), size_px, 3), _CAPTION_BG, dtype=np.uint8)
    for i, line in enumerate(lines):
        _put(band, line, (_MARGIN_PX, 16 + i * _LINE_PX))
    cv2.line(band, (0, band.shape[0] - 1), (size_px, band.shape[0] - 1), _JUNCTION_EDGE, 1)
    return np.vstack([band, img])


def write_scene_png(
    path: Path, scene: Scene, size_px: int = SIZE_PX, caption: list[str] | tuple[str, ...] = ()
) -> None:
    ok, data = cv2.imencode(".png", render_scene(scene, size_px, caption))
    if not ok:
        raise ReportError(f"{path}: PNG encoding failed")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data.tobytes())
    except OSError as err:
        raise ReportError(f"{path}: cannot write ({err})") from err
