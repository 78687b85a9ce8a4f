"""Bird's-eye scene snapshots for findings: the tables at a finding's first frame, as plain data."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import pandas as pd

from audit.ingest.tables import LogTables
from datalog.findings import Finding
from reports.model import BoxKind, Scene, SceneBox

_PEDESTRIAN = 4
_VEHICLES = {5, 6, 7, 8, 9}


def _kind(classification: int) -> BoxKind:
    if classification == _PEDESTRIAN:
        return BoxKind.PEDESTRIAN
    if classification in _VEHICLES:
        return BoxKind.VEHICLE
    return BoxKind.OTHER


def _witness_ids(finding: Finding) -> set[int]:
    """Track ids in the finding's evidence under keys that name vehicles (track_id(s),
    vehicle(s), lead, members)."""
    ids: set[int] = set()

    def add(value: object) -> None:
        if isinstance(value, bool):
            return
        if isinstance(value, int):
            ids.add(value)
        elif isinstance(value, list | tuple | set):
            for v in value:
                add(v)

    for key, value in finding.evidence.items():
        if key.endswith(("track_id", "track_ids", "vehicle", "vehicles", "lead", "members")):
            add(value)
    return ids


def _boxes(rows: pd.DataFrame, witnesses: set[int], kind: BoxKind | None) -> Iterable[SceneBox]:
    for r in rows.itertuples(index=False):
        yield SceneBox(
            track_id=int(r.track_id),
            x_m=float(r.x_m),
            y_m=float(r.y_m),
            yaw_rad=float(r.yaw_rad),
            length_m=float(r.length_m) if r.length_m > 0 else 4.5,
            width_m=float(r.width_m) if r.width_m > 0 else 1.9,
            kind=kind or _kind(int(r.classification)),
            highlighted=int(r.track_id) in witnesses,
        )


def _region(finding: Finding) -> np.ndarray | None:
    corners = finding.evidence.get("region_corners_m")
    if isinstance(corners, list | tuple) and len(corners) == 4:
        return np.asarray(corners, dtype=np.float64).reshape(4, 2)
    return None


def _stop_line(
    tables: LogTables, frame: int, half_width_m: float = 3.5
) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """The governing light's stop line at `frame`: across the ego heading, stop_dist_m ahead."""
    gov = tables.governing
    row = gov[gov["frame"] == frame]
    if row.empty or int(row["light_id"].iloc[0]) == 0:
        return None
    dist = float(row["stop_dist_m"].iloc[0])
    if not np.isfinite(dist):
        return None
    ego = tables.ego.iloc[frame]
    yaw = float(ego["yaw_rad"])
    cx = float(ego["x_m"]) + dist * np.cos(yaw)
    cy = float(ego["y_m"]) + dist * np.sin(yaw)
    nx, ny = -np.sin(yaw) * half_width_m, np.cos(yaw) * half_width_m
    return ((cx - nx, cy - ny), (cx + nx, cy + ny))


def scene_at(
    tables: LogTables,
    finding: Finding,
    view_half_m: float = 50.0,
    region: np.ndarray | None = None,
) -> Scene:
    """The scene at the finding's first frame; `region` (4, 2) is an obstacle search region,
    and the view widens to show it."""
    frame = int(finding.first_frame)
    ego = tables.ego.iloc[min(frame, len(tables.ego) - 1)]
    ex, ey = float(ego["x_m"]), float(ego["y_m"])
    if region is not None:
        reach = np.hypot(region[:, 0] - ex, region[:, 1] - ey)
        view_half_m = max(view_half_m, min(float(reach.max()) + 5.0, 200.0))
    witnesses = _witness_ids(finding)

    def near(df: pd.DataFrame) -> pd.DataFrame:
        at = df[df["frame"] == frame]
        keep = (np.abs(at["x_m"] - ex) < view_half_m * 1.5) & (
            np.abs(at["y_m"] - ey) < view_half_m * 1.5
        )
        return at[keep]

    boxes = list(_boxes(near(tables.objects), witnesses, None))
    claims = tables.object_claims.get(finding.source)
    if claims is not None:
        evidence_ids = {b.track_id for b in boxes}
        claimed = near(claims)
        boxes += [
            b for b in _boxes(claimed, witnesses, BoxKind.CLAIMED) if b.track_id not in evidence_ids
        ]
    polygons = tuple(
        np.asarray(p, dtype=np.float64)
        for p in tables.junctions["polygon"]
        if len(p)
        and np.min(np.hypot(np.asarray(p)[:, 0] - ex, np.asarray(p)[:, 1] - ey)) < view_half_m * 2
    )
    return Scene(
        stop_line=_stop_line(tables, frame),
        frame=frame,
        stamp_ns=int(ego["stamp_ns"]),
        ego_x_m=ex,
        ego_y_m=ey,
        ego_yaw_rad=float(ego["yaw_rad"]),
        boxes=tuple(boxes),
        junctions=polygons,
        region=region if region is not None else _region(finding),
        view_half_m=view_half_m,
    )
