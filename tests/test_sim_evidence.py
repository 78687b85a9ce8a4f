"""The manifest's evidence is the physics of the ego's own driving (audit/sim/inject.py):
its reaction time and its braking, never the auditor's rules."""

from __future__ import annotations

import dataclasses

import numpy as np

from audit.sim.config import ObstacleKind
from audit.sim.inject import REACTION_S, _visible_lane_changers, crossing_frames, flip_evidence
from audit.sim.world import GREEN, RED, Frame, Obstacle, SimObject, Trace

LIGHT = 7
DECEL = 4.5


def _trace(dist_m: np.ndarray, speed_mps: np.ndarray, state: int) -> Trace:
    frames = []
    for k, (d, v) in enumerate(zip(dist_m.tolist(), speed_mps.tolist())):
        on = d > -1.0  # past the line the light no longer governs
        frames.append(
            Frame(
                stamp_ns=k * 100_000_000,
                ego_x_m=0.0,
                ego_y_m=0.0,
                ego_yaw_rad=0.0,
                ego_speed_mps=v,
                ego_road="e",
                objects=(),
                has_light=on,
                light_id=LIGHT if on else 0,
                light_state=state if on else -1,
                stop_dist_m=d if on else float("nan"),
                view_light=None,
                light_states=(),
            )
        )
    return Trace(frames=frames, lights=[], obstacle=None)


def _drive(d0_m: float, v_mps: float, n: int = 80) -> tuple[np.ndarray, np.ndarray]:
    """A constant-speed approach from d0_m before the line (the ego sees a true green)."""
    d = d0_m - v_mps * 0.1 * np.arange(n)
    return d, np.full(n, v_mps)


def test_a_red_flip_needs_a_stand_longer_than_a_reaction_time() -> None:
    n = 60
    trace = _trace(np.full(n, 5.0), np.zeros(n), RED)
    frames = round(REACTION_S / 0.1)
    assert not flip_evidence(trace, {}, 10, 10 + frames, DECEL)  # exactly the reaction time
    assert flip_evidence(trace, {}, 10, 10 + frames + 5, DECEL)
    moving = _trace(np.full(n, 5.0), np.r_[np.zeros(20), np.full(n - 20, 1.0)], RED)
    assert not flip_evidence(moving, {}, 10, 40, DECEL)


def test_a_green_flip_is_evidence_when_the_ego_had_room_to_stop_and_went_on() -> None:
    # 10 m/s from 40 m: 10^2 / 80 = 1.25 m/s^2 would stop it when the red begins
    d, v = _drive(40.0, 10.0)
    trace = _trace(d, v, GREEN)
    crossings = crossing_frames(trace)
    assert flip_evidence(trace, crossings, 0, 30, DECEL)  # 3 s: 11 m out, 4.55 m/s^2 to stop
    # 1 s: it is still 31 m out, 1.6 m/s^2 would stop it; nothing is contradicted yet
    assert not flip_evidence(trace, crossings, 0, 10, DECEL)


def test_a_green_flip_that_begins_in_the_dilemma_zone_is_no_evidence() -> None:
    # 14 m/s from 20 m: 14^2 / 40 = 4.9 m/s^2 to stop, more than the ego's 4.5
    d, v = _drive(20.0, 14.0)
    trace = _trace(d, v, GREEN)
    assert not flip_evidence(trace, crossing_frames(trace), 0, 30, DECEL)


def test_a_crossing_after_the_flip_ended_is_no_evidence() -> None:
    # 10 m/s from 60 m: the flip ends 3.5 s in (25 m out, 2 m/s^2 to stop); it crosses at 6 s,
    # within 3 s of the flip's end (which the evidence counted until 2026-12-20)
    d, v = _drive(60.0, 10.0)
    trace = _trace(d, v, GREEN)
    crossings = crossing_frames(trace)
    assert crossings and 35 <= min(crossings) < 65
    assert not flip_evidence(trace, crossings, 0, 35, DECEL)


def test_obstacle_evidence_counts_only_road_users_leaving_its_lane() -> None:
    ob = Obstacle(1, ObstacleKind.VEHICLE, "e", 0, 100.0, 0.0, 100.0)
    seen = tuple(
        SimObject(i + 10, sid, 1, 0.0, 0.0, 0.0, 10.0, 4.5, 1.8, 1.5, "e", 1)
        for i, sid in enumerate(("a", "b", "c"))
    )
    trace = _trace(np.full(50, 100.0), np.full(50, 10.0), GREEN)
    trace.frames[:] = [dataclasses.replace(f, objects=seen) for f in trace.frames]
    trace.obstacle = ob
    # a and b move from lane 1 into the obstacle's lane 0 (keep right), c leaves lane 0
    trace.lane_changes = [(5, "a", 1, 0), (8, "b", 1, 0), (12, "c", 0, 1)]
    assert _visible_lane_changers(trace, 50) == {"c"}
    trace.lane_changes.append((20, "ego", 0, 1))
    assert _visible_lane_changers(trace, 50) == {"c", "ego"}


def test_obstacle_evidence_counts_swerves_seen_before_the_stretch_but_not_after_it() -> None:
    # the obstacle stands still: a swerve the ego saw before the hidden stretch began still
    # shows where it is; one after the stretch ended (the ego has passed it) does not count
    ob = Obstacle(1, ObstacleKind.VEHICLE, "e", 0, 100.0, 0.0, 100.0)
    seen = (SimObject(10, "a", 1, 0.0, 0.0, 0.0, 10.0, 4.5, 1.8, 1.5, "e", 1),)
    trace = _trace(np.full(60, 100.0), np.full(60, 10.0), GREEN)
    trace.frames[:] = [
        dataclasses.replace(f, objects=seen if k < 30 else ()) for k, f in enumerate(trace.frames)
    ]
    trace.obstacle = ob
    trace.lane_changes = [(3, "a", 0, 1), (40, "ego", 0, 1), (55, "b", 0, 1)]
    assert _visible_lane_changers(trace, 30) == {"a"}
    assert _visible_lane_changers(trace, 50) == {"a", "ego"}  # b is not in the ego's range


def test_a_green_flip_in_mid_approach_gives_the_ego_a_reaction_time() -> None:
    # 10 m/s from 40 m; the claim already showed this light green when the flip to red begins
    # 15 m later (25 m out), as in matrix4's ego_style=cautious tl_8004 at frame 112
    d, v = _drive(40.0, 10.0)
    trace = _trace(d, v, GREEN)
    crossings = crossing_frames(trace)
    # braking at once, 10^2 / 50 = 2.0 m/s^2 would stop it; after a reaction time (10 m
    # further) 10^2 / 30 = 3.3: a cautious ego (3.5 m/s^2) could still stop then. 1 s later
    # (15 m out) it has not braked: what a driver who saw the red a moment ago does too
    assert not flip_evidence(trace, crossings, 15, 25, 3.5)
    # 2 s: 5 m out at 10 m/s a second after it could have reacted: it went on
    assert flip_evidence(trace, crossings, 15, 35, 3.5)
    # 26 m out at 13 m/s, stopping after a reaction (13 m) takes 13^2 / 26 = 6.5 m/s^2:
    # a red that appears there without a yellow cannot be obeyed
    d, v = _drive(52.0, 13.0)
    trace = _trace(d, v, GREEN)
    assert not flip_evidence(trace, crossing_frames(trace), 20, 40, DECEL)


def test_a_light_first_claimed_red_was_seen_on_the_way_in() -> None:
    # the claim begins with the flip (the ego enters the light's claim range 29 m out at 13 m/s,
    # as in the sample town_grid_100): no reaction time is given, 13^2 / 58 = 2.9 m/s^2 stops it
    d, v = _drive(29.0, 13.0)
    trace = _trace(d, v, GREEN)
    assert flip_evidence(trace, crossing_frames(trace), 0, 20, DECEL)
