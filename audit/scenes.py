"""Bird's-eye scenes of findings: the tables around a finding's frames, as plain data.

A finding's picture shows the frame that carries its contradiction (`key_frame`), not its
first frame: for a red claim the ego went on under, the frame where the ego is nearest the
stop line; for a green claim the ego waits under, the frame where most cross traffic moves
through the junction ahead while the lead stands; for a missed obstacle, the frame where most
of the swerving cluster is near the estimated obstacle. Its clip is the seconds around the
finding. Every box carries its recent trail and heading; the road users' paths over the
seconds around the frame sketch the roads (the log has no lane map).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import pandas as pd

from audit.ingest.tables import LogTables
from datalog.findings import Finding
from datalog.vocab import LightState, ObstacleClaim
from reports.model import BoxKind, BoxRole, Scene, SceneBox

_PEDESTRIAN = 4
_VEHICLES = {5, 6, 7, 8, 9}
_ANIMAL = 1  # UNKNOWN_SMALL: what the log contract and the simulator give an animal
_OBSTACLES = {2, 3, 10}  # UNKNOWN_MEDIUM, UNKNOWN_BIG, BARRIER

TRAIL_S = 3.0  # each box's trail: its positions over the last seconds
TRAFFIC_S = 10.0  # the road users' paths drawn as the roads: the seconds either side
CLIP_MARGIN_S = 2.0  # a clip runs from this long before the finding to this long after it
CLIP_MAX_S = 14.0  # and at most this long (centred on the picture's frame)
CLIP_MAX_FRAMES = 35
MOVING_MPS = 2.0  # cross traffic faster than this moves through the junction
STANDING_MPS = 0.5


def _kind(classification: int) -> BoxKind:
    if classification == _PEDESTRIAN:
        return BoxKind.PEDESTRIAN
    if classification in _VEHICLES:
        return BoxKind.VEHICLE
    if classification == _ANIMAL:
        return BoxKind.ANIMAL
    if classification in _OBSTACLES:
        return BoxKind.OBSTACLE
    return BoxKind.OTHER


def _ints(value: object) -> set[int]:
    out: set[int] = set()
    if isinstance(value, bool):
        return out
    if isinstance(value, int):
        out.add(value)
    elif isinstance(value, list | tuple | set):
        for v in value:
            out |= _ints(v)
    return out


def _witness_ids(finding: Finding) -> set[int]:
    """Track ids in the finding's evidence under keys that name vehicles (track_id(s),
    vehicle(s), lead, members)."""
    ids: set[int] = set()
    for key, value in finding.evidence.items():
        if key.endswith(("track_id", "track_ids", "vehicle", "vehicles", "lead", "members")):
            ids |= _ints(value)
    return ids


def _cluster_ids(finding: Finding) -> set[int]:
    return set().union(
        *(_ints(v) for k, v in finding.evidence.items() if k.endswith("cluster_ids"))
    )


def _region(finding: Finding) -> np.ndarray | None:
    corners = finding.evidence.get("region_corners_m")
    if isinstance(corners, list | tuple) and len(corners) == 4:
        return np.asarray(corners, dtype=np.float64).reshape(4, 2)
    return None


class _ByFrame:
    """Rows of an object table by frame (sorted once, sliced by binary search)."""

    def __init__(self, df: pd.DataFrame) -> None:
        self.df = df.sort_values(["frame", "track_id"], kind="stable").reset_index(drop=True)
        self.frames = self.df["frame"].to_numpy(np.int64)
        self.xy = self.df[["x_m", "y_m"]].to_numpy(np.float64)
        self.tracks = self.df["track_id"].to_numpy(np.int64)
        self.speed = (
            self.df["speed_mps"].to_numpy(np.float64)
            if "speed_mps" in self.df
            else np.zeros(len(self.df))
        )

    def span(self, a: int, b: int) -> slice:
        """Rows of frames a..b (inclusive)."""
        lo, hi = np.searchsorted(self.frames, [a, b + 1])
        return slice(int(lo), int(hi))

    def at(self, frame: int) -> pd.DataFrame:
        return self.df.iloc[self.span(frame, frame)]

    def trails(self, a: int, b: int) -> dict[int, tuple[tuple[float, float], ...]]:
        s = self.span(a, b)
        out: dict[int, list[tuple[float, float]]] = {}
        for track, (x, y) in zip(self.tracks[s], self.xy[s]):
            out.setdefault(int(track), []).append((float(x), float(y)))
        return {k: tuple(v) for k, v in out.items()}


@dataclass(frozen=True)
class KeyFrame:
    frame: int
    why: str


class SceneBuilder:
    """Scenes of one log's findings; built once per log (indexes its tables)."""

    def __init__(self, tables: LogTables, clusters: pd.DataFrame | None = None) -> None:
        self.tables = tables
        self.objects = _ByFrame(tables.objects)
        self.claims = {s: _ByFrame(df) for s, df in tables.object_claims.items()}
        self.stamps = tables.stamps_ns
        n = len(self.stamps)
        self.period_s = float(np.median(np.diff(self.stamps)) / 1e9) if n > 1 else 0.1
        self.ego = tables.ego[["x_m", "y_m", "yaw_rad"]].to_numpy(np.float64)
        gov = tables.governing.set_index("frame")
        self.stop_dist = np.full(n, np.nan)
        self.light = np.zeros(n, dtype=np.int64)
        frames = gov.index.to_numpy(np.int64)
        ok = (frames >= 0) & (frames < n)
        self.stop_dist[frames[ok]] = gov["stop_dist_m"].to_numpy(np.float64)[ok]
        self.light[frames[ok]] = gov["light_id"].to_numpy(np.int64)[ok]
        self.junctions = [np.asarray(p, dtype=np.float64) for p in tables.junctions["polygon"]]
        self.members: dict[int, set[int]] = {}
        if clusters is not None and "member_ids" in clusters:
            for cid, ids in zip(clusters["cluster_id"], clusters["member_ids"]):
                self.members[int(cid)] = {int(i) for i in ids}

    # --- which frame --------------------------------------------------------------------

    def frames_of(self, seconds: float) -> int:
        return max(1, round(seconds / max(self.period_s, 1e-3)))

    def key_frame(self, finding: Finding) -> KeyFrame:
        """The frame of `finding` that carries its contradiction, and why it was chosen."""
        first, last = int(finding.first_frame), int(finding.last_frame)
        last = min(last, len(self.stamps) - 1)
        frames = np.arange(first, last + 1)
        if len(frames) == 0:
            return KeyFrame(first, "the finding's first frame")
        if finding.inferred == LightState.GREEN.value:
            dist = np.abs(self.stop_dist[frames])
            if np.isfinite(dist).any():
                f = int(frames[int(np.nanargmin(dist))])
                return KeyFrame(
                    f,
                    f"the ego nearest the stop line ({self.stop_dist[f]:.1f} m before it) "
                    f"while the claim said {finding.claimed}",
                )
        if finding.inferred == LightState.RED.value:
            moving = np.array([self._cross_moving(int(f)) for f in frames])
            lead = self._standing_witnesses(finding, frames)
            score = moving * 2 + lead
            middle = (first + last) / 2.0
            best = max(frames, key=lambda f: (score[f - first], -abs(f - middle)))
            f = int(best)
            parts = []
            if lead[f - first]:
                parts.append("the lead standing")
            if moving[f - first]:
                parts.append(f"{int(moving[f - first])} road users crossing the junction ahead")
            if not parts:
                parts.append("the ego waiting")
            return KeyFrame(
                f,
                f"{', '.join(parts)} while the claim said {finding.claimed}",
            )
        if finding.inferred == ObstacleClaim.OBSTACLE.value:
            near = self._members_near_obstacle(finding, frames)
            if near is not None:
                dist = np.hypot(
                    self.ego[frames, 0] - float(finding.obstacle_x_m or 0.0),
                    self.ego[frames, 1] - float(finding.obstacle_y_m or 0.0),
                )
                pick = int(np.lexsort((dist, -near))[0])  # most members near, then the ego nearest
                return KeyFrame(
                    int(frames[pick]),
                    f"{int(near[pick])} of the swerving cluster's vehicles within 60 m of the "
                    "estimated obstacle",
                )
        return KeyFrame(first, "the finding's first frame")

    def _junction_ahead(self, frame: int) -> np.ndarray | None:
        dist = self.stop_dist[frame]
        if not np.isfinite(dist):
            return None
        x, y, yaw = self.ego[frame]
        px, py = x + (dist + 5.0) * math.cos(yaw), y + (dist + 5.0) * math.sin(yaw)
        for poly in self.junctions:
            if len(poly) >= 3:
                contour = poly.astype(np.float32).reshape(-1, 1, 2)
                if cv2.pointPolygonTest(contour, (float(px), float(py)), False) >= 0:
                    return poly
        return None

    def _cross_moving(self, frame: int) -> int:
        poly = self._junction_ahead(frame)
        if poly is None:
            return 0
        s = self.objects.span(frame, frame)
        contour = poly.astype(np.float32).reshape(-1, 1, 2)
        count = 0
        for (x, y), speed in zip(self.objects.xy[s], self.objects.speed[s]):
            if (
                speed > MOVING_MPS
                and cv2.pointPolygonTest(contour, (float(x), float(y)), False) >= 0
            ):
                count += 1
        return count

    def _standing_witnesses(self, finding: Finding, frames: np.ndarray) -> np.ndarray:
        ids = _witness_ids(finding)
        out = np.zeros(len(frames), dtype=np.int64)
        for i, f in enumerate(frames):
            s = self.objects.span(int(f), int(f))
            hit = np.isin(self.objects.tracks[s], list(ids)) & (
                self.objects.speed[s] < STANDING_MPS
            )
            out[i] = int(hit.any())
        return out

    def _members_near_obstacle(self, finding: Finding, frames: np.ndarray) -> np.ndarray | None:
        if finding.obstacle_x_m is None or finding.obstacle_y_m is None:
            return None
        members = set().union(*(self.members.get(c, set()) for c in _cluster_ids(finding)))
        out = np.zeros(len(frames), dtype=np.int64)
        for i, f in enumerate(frames):
            s = self.objects.span(int(f), int(f))
            d = np.hypot(
                self.objects.xy[s, 0] - finding.obstacle_x_m,
                self.objects.xy[s, 1] - finding.obstacle_y_m,
            )
            out[i] = int((np.isin(self.objects.tracks[s], list(members)) & (d < 60.0)).sum())
        return out

    # --- the scene at a frame -----------------------------------------------------------

    def traffic(self, a: int, b: int) -> np.ndarray:
        """Where road users drove in frames a..b: the roads, as points (every 3rd frame)."""
        s = self.objects.span(a, b)
        keep = (self.objects.frames[s] - a) % 3 == 0
        points: np.ndarray = self.objects.xy[s][keep]
        return points

    def scene(
        self,
        finding: Finding,
        frame: int,
        *,
        region: np.ndarray | None = None,
        why: str = "",
        traffic: np.ndarray | None = None,
        view_half_m: float = 50.0,
        centre_xy: tuple[float, float] | None = None,
    ) -> Scene:
        """The scene at `frame`; `centre_xy` fixes the view (centre and `view_half_m`), else
        it follows the ego (widened to the estimated obstacle and region where there is one)."""
        n = len(self.stamps)
        frame = min(max(int(frame), 0), n - 1)
        ex, ey, eyaw = (float(v) for v in self.ego[frame])
        region = region if region is not None else _region(finding)
        obstacle = (
            (float(finding.obstacle_x_m), float(finding.obstacle_y_m))
            if finding.obstacle_x_m is not None and finding.obstacle_y_m is not None
            else None
        )
        centre = (ex, ey) if centre_xy is None else centre_xy
        if obstacle is not None and centre_xy is None:
            # between the ego and the estimated obstacle, wide enough for both (and the region)
            centre = ((ex + obstacle[0]) / 2.0, (ey + obstacle[1]) / 2.0)
            pts = [np.array([[ex, ey], obstacle])]
            if region is not None:
                pts.append(region)
            allpts = np.vstack(pts)
            reach = np.max(np.abs(allpts - np.array(centre)))
            view_half_m = min(max(view_half_m * 0.8, float(reach) + 10.0), 150.0)
        if traffic is None:
            k = self.frames_of(TRAFFIC_S)
            traffic = self.traffic(frame - k, frame + k)
        witnesses = _witness_ids(finding)
        members = set().union(*(self.members.get(c, set()) for c in _cluster_ids(finding)))
        trail_n = self.frames_of(TRAIL_S)
        trails = self.objects.trails(frame - trail_n, frame)
        cx, cy = centre

        def near(df: pd.DataFrame) -> pd.DataFrame:
            keep = (np.abs(df["x_m"] - cx) < view_half_m * 1.5) & (
                np.abs(df["y_m"] - cy) < view_half_m * 1.5
            )
            return df[keep]

        boxes = list(_boxes(near(self.objects.at(frame)), witnesses, members, trails, None))
        claims = self.claims.get(finding.source)
        if claims is not None:
            evidence_ids = {b.track_id for b in boxes}
            claim_trails = claims.trails(frame - trail_n, frame)
            boxes += [
                b
                for b in _boxes(
                    near(claims.at(frame)), witnesses, members, claim_trails, BoxKind.CLAIMED
                )
                if b.track_id not in evidence_ids
            ]
        polygons = tuple(
            p
            for p in self.junctions
            if len(p) and np.min(np.hypot(p[:, 0] - cx, p[:, 1] - cy)) < view_half_m * 2
        )
        ego_trail = tuple(
            (float(x), float(y)) for x, y, _ in self.ego[max(frame - trail_n, 0) : frame + 1]
        )
        return Scene(
            stop_line=self._stop_line(frame),
            frame=frame,
            stamp_ns=int(self.stamps[frame]),
            ego_x_m=ex,
            ego_y_m=ey,
            ego_yaw_rad=eyaw,
            boxes=tuple(boxes),
            junctions=polygons,
            region=region,
            view_half_m=view_half_m,
            time_s=round((int(self.stamps[frame]) - int(self.stamps[0])) / 1e9, 3),
            ego_trail=ego_trail,
            traffic=traffic,
            obstacle_xy=obstacle,
            centre_xy=None if centre == (ex, ey) else centre,
            why=why,
        )

    def _stop_line(
        self, frame: int, half_width_m: float = 3.5
    ) -> tuple[tuple[float, float], tuple[float, float]] | None:
        """The governing light's stop line at `frame`: across the ego heading, stop_dist_m
        ahead."""
        if self.light[frame] == 0 or not np.isfinite(self.stop_dist[frame]):
            return None
        dist = float(self.stop_dist[frame])
        x, y, yaw = (float(v) for v in self.ego[frame])
        cx, cy = x + dist * math.cos(yaw), y + dist * math.sin(yaw)
        nx, ny = -math.sin(yaw) * half_width_m, math.cos(yaw) * half_width_m
        return ((cx - nx, cy - ny), (cx + nx, cy + ny))

    def picture(self, finding: Finding, region: np.ndarray | None = None) -> Scene:
        key = self.key_frame(finding)
        return self.scene(finding, key.frame, region=region, why=key.why)

    def clip_frames(self, finding: Finding, key: int) -> list[int]:
        """The frames of the finding's clip: from CLIP_MARGIN_S before it to CLIP_MARGIN_S
        after it, at most CLIP_MAX_S (centred on `key`), at most CLIP_MAX_FRAMES frames."""
        n = len(self.stamps)
        margin = self.frames_of(CLIP_MARGIN_S)
        a, b = int(finding.first_frame) - margin, int(finding.last_frame) + margin
        most = self.frames_of(CLIP_MAX_S)
        if b - a + 1 > most:
            a = min(max(key - most // 2, a), b - most + 1)
            b = a + most - 1
        a, b = max(a, 0), min(b, n - 1)
        step = max(1, math.ceil((b - a + 1) / CLIP_MAX_FRAMES))
        frames = list(range(a, b + 1, step))
        if key not in frames and a <= key <= b:
            frames = sorted({*frames, key})
        return frames

    def clip(self, finding: Finding, picture: Scene) -> list[Scene]:
        frames = self.clip_frames(finding, picture.frame)
        if not frames:
            return []
        k = self.frames_of(TRAFFIC_S)
        traffic = self.traffic(frames[0] - k, frames[-1] + k)
        centre, half = None, picture.view_half_m
        if picture.obstacle_xy is not None:
            # one view for the whole clip: the ego's path through it, the estimate, the region
            pts = [self.ego[frames, :2], np.array([picture.obstacle_xy])]
            if picture.region is not None:
                pts.append(picture.region)
            allpts = np.vstack(pts)
            lo, hi = allpts.min(axis=0), allpts.max(axis=0)
            centre = (float(lo[0] + hi[0]) / 2.0, float(lo[1] + hi[1]) / 2.0)
            half = min(float(np.max(hi - lo)) / 2.0 + 10.0, 150.0)
        return [
            self.scene(
                finding,
                f,
                region=picture.region,
                why=picture.why if f == picture.frame else "",
                traffic=traffic,
                view_half_m=half,
                centre_xy=centre,
            )
            for f in frames
        ]


def _boxes(
    rows: pd.DataFrame,
    witnesses: set[int],
    members: set[int],
    trails: Mapping[int, Sequence[tuple[float, float]]],
    kind: BoxKind | None,
) -> Iterable[SceneBox]:
    for r in rows.itertuples(index=False):
        track = int(r.track_id)
        role = (
            BoxRole.WITNESS
            if track in witnesses
            else BoxRole.MEMBER
            if track in members
            else BoxRole.NONE
        )
        yield SceneBox(
            track_id=track,
            x_m=float(r.x_m),
            y_m=float(r.y_m),
            yaw_rad=float(r.yaw_rad),
            length_m=float(r.length_m) if r.length_m > 0 else 4.5,
            width_m=float(r.width_m) if r.width_m > 0 else 1.9,
            kind=kind or _kind(int(r.classification)),
            highlighted=role != BoxRole.NONE,
            role=role,
            speed_mps=float(getattr(r, "speed_mps", 0.0)),
            trail=tuple(trails.get(track, ())),
        )


def scene_at(
    tables: LogTables,
    finding: Finding,
    view_half_m: float = 50.0,
    region: np.ndarray | None = None,
) -> Scene:
    """The scene at the frame that carries the finding's contradiction (`key_frame`)."""
    builder = SceneBuilder(tables)
    key = builder.key_frame(finding)
    return builder.scene(finding, key.frame, region=region, why=key.why, view_half_m=view_half_m)
