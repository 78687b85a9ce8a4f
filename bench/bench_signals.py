"""Time the signal layer on a synthetic 10-minute, 10 Hz log with 100 vehicles.

    python bench/bench_signals.py [--minutes 10] [--vehicles 100]

The world is a counter-clockwise rectangular loop (600 m x 300 m) of two lanes with a junction
polygon at each corner; every vehicle drives it at its own speed, weaves between the lanes
(a 3 s lane change every 30-60 s), and a tenth of them stop for 5 s now and then. The ego is
one more vehicle with a light governing it before each corner.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd

from audit.config import AuditConfig
from audit.ingest.tables import (
    EGO_COLUMNS,
    GOVERNING_COLUMNS,
    JUNCTION_COLUMNS,
    LIGHT_CLAIM_COLUMNS,
    LIGHT_COLUMNS,
    OBJECT_COLUMNS,
    LogTables,
)
from audit.signals import build_clusters, build_events, build_facts

PERIOD_S = 0.1
WIDTH_M, HEIGHT_M = 600.0, 300.0
PERIMETER_M = 2 * (WIDTH_M + HEIGHT_M)
CORNERS = np.array([[0.0, 0.0], [WIDTH_M, 0.0], [WIDTH_M, HEIGHT_M], [0.0, HEIGHT_M]])


def loop_pose(s_m: np.ndarray, lateral_m: np.ndarray) -> tuple[np.ndarray, ...]:
    """Position and heading at arc s on the loop, shifted lateral_m to the left."""
    s = np.mod(s_m, PERIMETER_M)
    bounds = np.cumsum([WIDTH_M, HEIGHT_M, WIDTH_M, HEIGHT_M])
    side = np.searchsorted(bounds, s, side="right").clip(0, 3)
    along = s - np.r_[0.0, bounds[:-1]][side]
    heading = side * (np.pi / 2)
    x = CORNERS[side, 0] + along * np.cos(heading) - lateral_m * np.sin(heading)
    y = CORNERS[side, 1] + along * np.sin(heading) + lateral_m * np.cos(heading)
    return x, y, np.arctan2(np.sin(heading), np.cos(heading))


def synthetic_tables(minutes: float, vehicles: int, seed: int = 0) -> LogTables:
    rng = np.random.default_rng(seed)
    n = int(minutes * 60 / PERIOD_S)
    t = np.arange(n) * PERIOD_S
    count = vehicles + 1  # row 0 is the ego
    speed = rng.uniform(8.0, 14.0, count)[:, None] * np.ones((1, n))
    stoppers = rng.random(count) < 0.1
    stop_phase = rng.uniform(0, 60, count)[:, None]
    speed[stoppers] *= (np.mod(t[None, :] + stop_phase, 60.0) > 5.0)[stoppers]
    s = rng.uniform(0, PERIMETER_M, count)[:, None] + np.cumsum(speed * PERIOD_S, axis=1)
    period = rng.uniform(60, 120, count)[:, None]
    weave = np.clip(
        0.5 + 5 * np.sin(2 * np.pi * t / period + rng.uniform(0, 6.3, (count, 1))), 0, 1
    )
    lateral = -1.6 - 3.2 * weave  # right-hand traffic: lanes to the right of the centre line
    x, y, yaw = loop_pose(s, lateral)
    stamps = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 100_000_000
    ego = pd.DataFrame(
        {
            "frame": np.arange(n),
            "stamp_ns": stamps,
            "x_m": x[0],
            "y_m": y[0],
            "yaw_rad": yaw[0],
            "speed_mps": speed[0],
        }
    ).astype(EGO_COLUMNS)
    objects = pd.DataFrame(
        {
            "frame": np.tile(np.arange(n), vehicles),
            "stamp_ns": np.tile(stamps, vehicles),
            "track_id": np.repeat(np.arange(1, count), n),
            "classification": 6,
            "x_m": x[1:].ravel(),
            "y_m": y[1:].ravel(),
            "yaw_rad": yaw[1:].ravel(),
            "speed_mps": speed[1:].ravel(),
            "length_m": 4.5,
            "width_m": 1.9,
        }
    ).astype(OBJECT_COLUMNS)
    # the light before each corner governs the ego over the last 60 m of a side
    bounds = np.cumsum([0.0, WIDTH_M, HEIGHT_M, WIDTH_M, HEIGHT_M])
    sm = np.mod(s[0], PERIMETER_M)
    to_corner = bounds[np.searchsorted(bounds, sm, side="right")] - sm - 10.0
    on = (to_corner >= 0) & (to_corner <= 60)
    governing = pd.DataFrame(
        {
            "frame": np.arange(n),
            "light_id": np.where(on, 1, 0),
            "stop_dist_m": np.where(on, to_corner, np.nan),
        }
    ).astype(GOVERNING_COLUMNS)
    states = rng.choice(["red", "green", "yellow"], n)
    claims = pd.DataFrame(
        {
            "frame": np.arange(n),
            "stamp_ns": stamps,
            "has_light": on,
            "light_id": np.where(on, 1, 0),
            "state": pd.array(states, dtype="string"),
            "confidence": 1.0,
        }
    ).astype(LIGHT_CLAIM_COLUMNS)
    junctions = pd.DataFrame(
        {
            "junction_id": np.arange(4),
            "signalized": True,
            "polygon": [
                c + np.array([[-10, -10], [10, -10], [10, 10], [-10, 10]]) for c in CORNERS
            ],
        }
    ).astype(JUNCTION_COLUMNS)
    return LogTables(
        bag="bench",
        path="bench.bag",
        ego=ego,
        ego_id=None,
        objects=objects,
        object_claims={"/labels/objects": objects},
        light_claims={"/labels/traffic_light": claims},
        lights=pd.DataFrame({c: pd.Series(dtype=d) for c, d in LIGHT_COLUMNS.items()}),
        governing=governing,
        junctions=junctions,
        junctions_approximated=False,
        camera=None,
        truth_light=None,
        truth_objects=None,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--vehicles", type=int, default=100)
    args = parser.parse_args()
    cfg = AuditConfig()
    t0 = time.perf_counter()
    tables = synthetic_tables(args.minutes, args.vehicles)
    t1 = time.perf_counter()
    events = build_events(tables, cfg.signals)
    t2 = time.perf_counter()
    clusters = build_clusters(events, tables, cfg.clusters)
    t3 = time.perf_counter()
    facts = build_facts(tables, events, clusters, cfg.signals)
    t4 = time.perf_counter()
    print(f"log: {tables.n_frames} frames, {len(tables.objects)} object rows")
    print(f"synthesis {t1 - t0:6.2f} s (not part of the layer)")
    print(
        f"events    {t2 - t1:6.2f} s  {len(events)} events "
        f"{events['behaviour'].value_counts().to_dict()}"
    )
    print(
        f"clusters  {t3 - t2:6.2f} s  {len(clusters)} clusters "
        f"{clusters['behaviour'].value_counts().to_dict()}"
    )
    print(
        f"facts     {t4 - t3:6.2f} s  {sum(map(len, facts.values()))} facts "
        f"{ {k: len(v) for k, v in facts.items() if v} }"
    )
    print(f"total     {t4 - t1:6.2f} s")


if __name__ == "__main__":
    main()
