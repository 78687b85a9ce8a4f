"""Tracker-grade object lists: what a perception stack would publish on `/carla/objects`.

Applied to the evidence topic only; `/labels/objects` and `/ground_truth/objects` stay clean.
All randomness comes from `np.random.default_rng([seed, 11])`, so a clean tracker (the
default) draws nothing and the lists are the truth itself. Per frame, in this order:

1. latency: the list shows the objects of `latency_frames` frames ago (stamped now);
2. id switches: with `id_switch_prob` per object and frame a track takes a new id (from
   `SWITCHED_ID_BASE` up) and keeps it until the next switch;
3. drops: each detection is missing with `drop_prob`;
4. jitter: Gaussian noise on the box centre (per axis), heading and speed;
5. false tracks: `false_track_rate_hz` new ones per second, each a car-sized box standing
   4-40 m from the ego for 2..`false_track_frames` frames, ids from `FALSE_ID_BASE` up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from audit.sim.config import TrackerNoise
from audit.sim.fleet import CLS_CAR
from audit.sim.world import SimObject, Trace

SWITCHED_ID_BASE = 500_000
FALSE_ID_BASE = 900_000


@dataclass
class _FalseTrack:
    obj: SimObject
    frames_left: int


def tracker_objects(trace: Trace, noise: TrackerNoise, seed: int) -> list[tuple[SimObject, ...]]:
    """The object list `/carla/objects` publishes on every frame."""
    truth = [f.objects for f in trace.frames]
    if noise.clean:
        return truth
    rng = np.random.default_rng([seed, 11])
    ids: dict[int, int] = {}  # true id -> published id
    next_switched = SWITCHED_ID_BASE
    next_false = FALSE_ID_BASE
    false_tracks: list[_FalseTrack] = []
    p_false = noise.false_track_rate_hz * trace.step_s
    heading_std = math.radians(noise.heading_std_deg)
    out: list[tuple[SimObject, ...]] = []
    for k, f in enumerate(trace.frames):
        seen = truth[max(0, k - noise.latency_frames)]
        listed: list[SimObject] = []
        for o in seen:
            if noise.id_switch_prob > 0 and rng.random() < noise.id_switch_prob:
                ids[o.id] = next_switched
                next_switched += 1
            if noise.drop_prob > 0 and rng.random() < noise.drop_prob:
                continue
            dx, dy, dyaw, dv = rng.normal(0.0, 1.0, 4)
            listed.append(
                replace(
                    o,
                    id=ids.get(o.id, o.id),
                    x_m=o.x_m + noise.pos_std_m * dx,
                    y_m=o.y_m + noise.pos_std_m * dy,
                    yaw_rad=_wrap(o.yaw_rad + heading_std * dyaw),
                    speed_mps=max(0.0, o.speed_mps + noise.speed_std_mps * dv),
                )
            )
        if p_false > 0 and rng.random() < p_false:
            dist = rng.uniform(4.0, 40.0)
            bearing = f.ego_yaw_rad + rng.uniform(-math.pi / 3, math.pi / 3)
            obj = SimObject(
                id=next_false,
                sumo_id="",
                classification=CLS_CAR,
                x_m=f.ego_x_m + dist * math.cos(bearing),
                y_m=f.ego_y_m + dist * math.sin(bearing),
                yaw_rad=f.ego_yaw_rad,
                speed_mps=0.0,
                length_m=4.5,
                width_m=1.8,
                height_m=1.5,
                road="",
                lane=0,
            )
            next_false += 1
            life = int(rng.integers(2, noise.false_track_frames + 1))
            false_tracks.append(_FalseTrack(obj, life))
        for ft in false_tracks:
            listed.append(ft.obj)
            ft.frames_left -= 1
        false_tracks = [ft for ft in false_tracks if ft.frames_left > 0]
        out.append(tuple(listed))
    return out


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
