"""A tiny builder of hand-made LogTables for the signal-layer tests (and tests of the builder).

The world: roads run east along y = 0 (lane 0) and y = 3.2 (lane 1); a junction polygon is the
square x 90..110, y -10..10; the light 7 governs traffic heading east with its stop line at
x = 88 (governed from 60 m before it). 10 Hz, frame f at t0 + f * 0.1 s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from audit.ingest.tables import (
    EGO_COLUMNS,
    GOVERNING_COLUMNS,
    JUNCTION_COLUMNS,
    LIGHT_CLAIM_COLUMNS,
    LIGHT_COLUMNS,
    OBJECT_COLUMNS,
    LogTables,
)

PERIOD_S = 0.1
T0_NS = 1_700_000_000_000_000_000
LANE_W_M = 3.2
STOP_LINE_X_M = 88.0
LIGHT_ID = 7
JUNCTION = np.array([[90.0, -10.0], [110.0, -10.0], [110.0, 10.0], [90.0, 10.0]])
JUNCTION_ID = 3


def stamps(n: int) -> np.ndarray:
    return T0_NS + np.arange(n, dtype=np.int64) * int(PERIOD_S * 1e9)


def profile_x(
    n: int, x0_m: float, speed_mps: float, stop_at_x_m: float | None = None
) -> np.ndarray:
    """Positions along a line at constant speed, halting at stop_at_x_m (if given)."""
    x = x0_m + np.arange(n) * speed_mps * PERIOD_S
    return np.minimum(x, stop_at_x_m) if stop_at_x_m is not None else x


def track(
    track_id: int,
    x_m: np.ndarray,
    y_m: np.ndarray,
    *,
    classification: int = 6,
    heading_rad: float = 0.0,
    first_frame: int = 0,
    length_m: float = 4.5,
    width_m: float = 1.9,
) -> pd.DataFrame:
    """One track in OBJECT_COLUMNS; speed and yaw from the positions (yaw held while standing)."""
    x_m, y_m = np.asarray(x_m, np.float64), np.asarray(y_m, np.float64)
    n = len(x_m)
    vx = np.gradient(x_m) / PERIOD_S if n > 1 else np.zeros(n)
    vy = np.gradient(y_m) / PERIOD_S if n > 1 else np.zeros(n)
    speed = np.hypot(vx, vy)
    yaw = pd.Series(np.where(speed > 0.05, np.arctan2(vy, vx), np.nan)).ffill().fillna(heading_rad)
    frames = first_frame + np.arange(n, dtype=np.int64)
    return pd.DataFrame(
        {
            "frame": frames,
            "stamp_ns": stamps(first_frame + n)[first_frame:],
            "track_id": np.full(n, track_id, dtype=np.int64),
            "classification": np.full(n, classification, dtype=np.int64),
            "x_m": x_m,
            "y_m": y_m,
            "yaw_rad": yaw.to_numpy(np.float64),
            "speed_mps": np.where(speed < 1e-6, 0.0, speed),
            "length_m": np.full(n, length_m),
            "width_m": np.full(n, width_m),
        }
    ).astype(OBJECT_COLUMNS)


def lane_change(
    n: int,
    x0_m: float,
    speed_mps: float,
    at_x_m: float,
    y0_m: float = 0.0,
    shift_m: float = LANE_W_M,
    duration_s: float = 3.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A drive east that shifts sideways by shift_m (cosine profile) from at_x_m on."""
    x = profile_x(n, x0_m, speed_mps)
    length = speed_mps * duration_s
    u = np.clip((x - at_x_m) / length, 0.0, 1.0)
    return x, y0_m + shift_m * (1.0 - np.cos(np.pi * u)) / 2.0


def turn_through_junction(
    n: int, speed_mps: float, left: bool, y_lane_m: float = -1.6
) -> tuple[np.ndarray, np.ndarray]:
    """East from x = 40 to the junction centre, then north (left) or south (right)."""
    s = np.arange(n) * speed_mps * PERIOD_S
    to_centre = 100.0 - 40.0
    x = np.where(s < to_centre, 40.0 + s, 100.0)
    sign = 1.0 if left else -1.0
    y = np.where(s < to_centre, y_lane_m, y_lane_m + sign * (s - to_centre))
    return x, y


def objects_table(*tracks: pd.DataFrame) -> pd.DataFrame:
    if not tracks:
        return pd.DataFrame({c: pd.Series(dtype=d) for c, d in OBJECT_COLUMNS.items()})
    return pd.concat(tracks, ignore_index=True).astype(OBJECT_COLUMNS)


def governing_for(ego_x_m: np.ndarray, governed: bool = True) -> pd.DataFrame:
    """Light 7 governs the ego from 60 m before the stop line until it crosses it."""
    dist = STOP_LINE_X_M - np.asarray(ego_x_m)
    on = governed & (dist >= 0.0) & (dist <= 60.0)
    return pd.DataFrame(
        {
            "frame": np.arange(len(dist), dtype=np.int64),
            "light_id": np.where(on, LIGHT_ID, 0).astype(np.int64),
            "stop_dist_m": np.where(on, dist, np.nan),
        }
    ).astype(GOVERNING_COLUMNS)


def light_claims(n: int, state: str, has_light: np.ndarray | None = None) -> pd.DataFrame:
    has = np.ones(n, dtype=bool) if has_light is None else has_light
    return pd.DataFrame(
        {
            "frame": np.arange(n, dtype=np.int64),
            "stamp_ns": stamps(n),
            "has_light": has,
            "light_id": np.where(has, LIGHT_ID, 0).astype(np.int64),
            "state": pd.array([state if h else "unknown" for h in has], dtype="string"),
            "confidence": np.ones(n),
        }
    ).astype(LIGHT_CLAIM_COLUMNS)


@dataclass
class Scene:
    """Ego trajectory plus road users; `tables()` assembles LogTables."""

    ego_x_m: np.ndarray
    ego_y_m: np.ndarray
    objects: list[pd.DataFrame] = field(default_factory=list)
    junctions: bool = True
    governed: bool = True
    light_claims: dict[str, pd.DataFrame] = field(default_factory=dict)
    object_claims: dict[str, pd.DataFrame] = field(default_factory=dict)

    def tables(self) -> LogTables:
        ego_obj = track(0, self.ego_x_m, self.ego_y_m)
        ego = ego_obj[["frame", "stamp_ns", "x_m", "y_m", "yaw_rad", "speed_mps"]].astype(
            EGO_COLUMNS
        )
        junctions = pd.DataFrame(
            {
                "junction_id": pd.Series([JUNCTION_ID] if self.junctions else [], dtype="int64"),
                "signalized": pd.Series([True] if self.junctions else [], dtype="bool"),
                "polygon": pd.Series([JUNCTION] if self.junctions else [], dtype="object"),
            }
        ).astype(JUNCTION_COLUMNS)
        lights = pd.DataFrame({c: pd.Series(dtype=d) for c, d in LIGHT_COLUMNS.items()})
        return LogTables(
            bag="hand",
            path="hand.bag",
            ego=ego,
            ego_id=None,
            objects=objects_table(*self.objects),
            object_claims=self.object_claims,
            light_claims=self.light_claims,
            lights=lights,
            governing=governing_for(self.ego_x_m, self.governed),
            junctions=junctions,
            junctions_approximated=False,
            camera=None,
            truth_light=None,
            truth_objects=None,
        )


def _dtypes_match(table: pd.DataFrame, layout: dict[str, str]) -> bool:
    return list(table.columns) == list(layout) and all(
        str(table[c].dtype) == d or (d == "string" and "str" in str(table[c].dtype))
        for c, d in layout.items()
    )


def test_builder_tables_follow_the_ingest_layouts() -> None:
    n = 50
    scene = Scene(
        profile_x(n, 0.0, 10.0),
        np.zeros(n),
        objects=[track(4, profile_x(n, 20.0, 10.0), np.zeros(n))],
        light_claims={"/labels/traffic_light": light_claims(n, "red")},
    )
    tables = scene.tables()
    assert _dtypes_match(tables.ego, EGO_COLUMNS)
    assert _dtypes_match(tables.objects, OBJECT_COLUMNS)
    assert _dtypes_match(tables.governing, GOVERNING_COLUMNS)
    assert _dtypes_match(tables.light_claims["/labels/traffic_light"], LIGHT_CLAIM_COLUMNS)
    assert tables.n_frames == n


def test_builder_speed_and_heading_follow_the_positions() -> None:
    x, y = lane_change(100, 0.0, 10.0, at_x_m=30.0)
    t = track(1, x, y)
    assert np.allclose(t["speed_mps"].iloc[:20], 10.0)
    assert y[-1] == LANE_W_M
    assert t["yaw_rad"].max() > 0.05  # heads left while shifting
    x, y = turn_through_junction(150, 8.0, left=True)
    t = track(2, x, y)
    assert abs(t["yaw_rad"].iloc[-1] - np.pi / 2) < 1e-6
