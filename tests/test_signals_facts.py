"""Per-frame signal facts: each predicate fires where it should and nowhere else."""

from __future__ import annotations

import numpy as np
import pytest
from test_signals_builder import (
    JUNCTION_ID,
    LIGHT_ID,
    STOP_LINE_X_M,
    Scene,
    lane_change,
    light_claims,
    objects_table,
    profile_x,
    track,
)

from audit.config import AuditConfig
from audit.signals import build_clusters, build_events, build_facts
from datalog.vocab import SIGNALS, check_fact_row

Facts = dict[str, list[tuple[int | str, ...]]]
N = 300


def _facts(scene: Scene, cfg: AuditConfig | None = None, frames: np.ndarray | None = None) -> Facts:
    cfg = cfg or AuditConfig()
    tables = scene.tables()
    events = build_events(tables, cfg.signals)
    clusters = build_clusters(events, tables, cfg.clusters)
    facts = build_facts(tables, events, clusters, cfg.signals, frames)
    assert set(facts) == set(SIGNALS)
    for name, rows in facts.items():
        for row in rows:
            check_fact_row(name, row)
    return facts


def _frames(rows: list[tuple[int | str, ...]]) -> set[int]:
    return {int(r[0]) for r in rows}


def _cross_car(track_id: int, t0: int) -> object:
    """A car heading north through the junction, entering it 3 s after t0."""
    y = -40.0 + np.arange(N - t0) * 10.0 * 0.1
    return track(track_id, np.full(N - t0, 98.4), y, first_frame=t0)


def _red_light_scene(claim: str = "green") -> Scene:
    """A lead car stops with its front on the stop line, the ego behind it; cross traffic flows."""
    lead = track(1, profile_x(N, 40.0, 10.0, stop_at_x_m=STOP_LINE_X_M - 2.25), np.zeros(N))
    cross = [_cross_car(30 + i, t0) for i, t0 in enumerate((60, 100, 140))]
    return Scene(
        profile_x(N, 20.0, 10.0, stop_at_x_m=78.0),
        np.zeros(N),
        objects=[lead, *cross],
        light_claims={"/labels/traffic_light": light_claims(N, claim)},
    )


def _free_flow_scene() -> Scene:
    """Everyone drives east through the junction at 10 m/s: a green light, nothing odd."""
    cars = [
        track(i, profile_x(N, 35.0 + 15.0 * i, 10.0), np.full(N, 3.2 * (i % 2)))
        for i in range(1, 5)
    ]
    return Scene(
        profile_x(N, 20.0, 10.0),
        np.zeros(N),
        objects=cars,
        light_claims={"/labels/traffic_light": light_claims(N, "green")},
    )


def test_red_light_scene_signals() -> None:
    facts = _facts(_red_light_scene())
    governed = {int(r[0]): r for r in facts["governed"]}
    assert all(r[1] == LIGHT_ID for r in governed.values())
    assert min(governed) == 8  # 60 m before the line
    assert governed[10][2] == round((STOP_LINE_X_M - 30.0) * 100)

    # the lead stands with its front on the line from about frame 46 on
    stopped = {int(r[0]): r for r in facts["lead_stopped"]}
    assert min(stopped) >= 40 and set(range(60, N)) <= set(stopped)
    assert {r[1] for r in stopped.values()} == {1}
    assert all(abs(int(r[2])) <= 5 for r in stopped.values())

    # the ego stands 10 m before the line from frame 58 on, waiting (never proceeding)
    waiting = {int(r[0]): int(r[1]) for r in facts["ego_waiting"]}
    assert set(waiting) == set(range(59, N)) or set(waiting) == set(range(58, N))
    assert set(waiting.values()) == {1000}
    assert not facts["ego_proceeds"]

    moving = facts["cross_moving"]
    assert {r[1] for r in moving} == {30, 31, 32}
    assert all(r[2] == 1000 for r in moving)
    # car 30 is inside (or within 2 m of) the junction from y = -12 to 12: frames 88..112
    assert _frames([r for r in moving if r[1] == 30]) == set(range(88, 113))

    flow = facts["cross_flow"]
    assert flow and {r[2] for r in flow} == {3}
    assert _frames(flow) <= set(range(90, 191))  # the last car leaves at frame 190
    assert not facts["lane_change_cluster"] and not facts["blocker_ahead"]
    assert not facts["ego_in_junction"]
    assert _frames(facts["claim_light"]) == set(range(N))
    assert {r[1:] for r in facts["claim_light"]} == {("/labels/traffic_light", "green")}


def test_free_flow_is_the_identity() -> None:
    facts = _facts(_free_flow_scene())
    for name in ("ego_waiting", "lead_stopped", "blocker_ahead", "cross_moving", "cross_flow"):
        assert not facts[name], name
    assert not facts["lane_change_cluster"] and not facts["claimed_object_ahead"]
    assert facts["governed"] and facts["ego_proceeds"]
    # the lead (car 2, 30 m ahead in the ego's lane) crosses the line while the ego is governed
    assert {r[1] for r in facts["lead_proceeds"]} == {2}
    assert {r[1] for r in facts["ego_in_junction"]} == {JUNCTION_ID}
    inside = _frames(facts["ego_in_junction"])
    assert set(range(71, 90)) <= inside <= set(range(70, 91))  # x from 90 to 110


def test_ego_proceeds_only_within_the_horizon() -> None:
    facts = _facts(_free_flow_scene())
    proceeds = {int(r[0]): r for r in facts["ego_proceeds"]}
    # 10 m/s, the line at x = 88, horizon 4 s: from 40 m before it (frame 28) until it
    assert set(proceeds) == set(range(28, 69))
    assert all(r[2] == 1000 for r in proceeds.values())
    assert proceeds[48][1] == 2000


def test_blockers_in_the_path_only() -> None:
    walker_in = track(50, np.full(N, 60.0), np.full(N, 0.5), classification=4, length_m=0.5)
    walker_out = track(51, np.full(N, 60.0), np.full(N, 8.0), classification=4, length_m=0.5)
    parked_across = track(52, np.full(N, 70.0), np.zeros(N), heading_rad=np.pi / 2)
    scene = Scene(
        profile_x(N, 20.0, 10.0, stop_at_x_m=50.0),
        np.zeros(N),
        objects=[walker_in, walker_out, parked_across],
    )
    facts = _facts(scene)
    blockers = facts["blocker_ahead"]
    assert {r[1] for r in blockers} == {50, 52}
    at_stand = {r[1]: r[2] for r in blockers if r[0] == 200}
    assert at_stand[50] == round((60.0 - 0.25 - 50.0) * 100)
    assert not facts["lead_stopped"]  # a car across the lane is no lead


def test_lane_change_cluster_and_claimed_objects_ahead() -> None:
    obstacle = track(10, np.full(N, 200.0), np.zeros(N))
    mover = track(11, profile_x(N, 150.0, 12.0), np.full(N, 3.2))
    cars = [obstacle, mover]
    for i, (t0, at_x) in enumerate(((0, 168.0), (40, 169.5), (80, 171.0))):
        x, y = lane_change(N - t0, 100.0, 12.0, at_x_m=at_x)
        cars.append(track(20 + i, x, y, first_frame=t0))
    ego_x, ego_y = lane_change(N, 60.0, 12.0, at_x_m=170.0)
    scene = Scene(
        ego_x,
        ego_y,
        objects=cars,
        junctions=False,
        governed=False,
        object_claims={
            "/labels/objects": objects_table(obstacle, mover),
            "/perception/objects": objects_table(mover),
        },
    )
    facts = _facts(scene)
    clusters = {(r[1], r[2], r[3]) for r in facts["lane_change_cluster"]}
    assert len(clusters) == 1
    cid, behaviour, members = clusters.pop()
    assert (behaviour, members) == ("change_lane_left", 4)
    in_cluster = [r for r in facts["ego_in_cluster"] if r[1] == cid]
    assert _frames(in_cluster) == _frames(facts["lane_change_cluster"])
    ahead = facts["claimed_object_ahead"]
    # the standing obstacle is claimed by the labels only; the moving car never counts
    assert {(r[1], r[2], r[3]) for r in ahead} == {("/labels/objects", cid, 10)}
    assert _frames(ahead) == _frames(facts["lane_change_cluster"])
    assert sorted(facts["object_source"]) == [("/labels/objects",), ("/perception/objects",)]
    assert not facts["cluster_junction_dist"] and not facts["merge_ahead"]


def test_cluster_near_a_junction_reports_its_distance() -> None:
    cars = []
    for i, (t0, at_x) in enumerate(((0, 60.0), (40, 61.0))):
        x, y = lane_change(N - t0, 10.0, 8.0, at_x_m=at_x)
        cars.append(track(20 + i, x, y, first_frame=t0))
    scene = Scene(profile_x(N, 0.0, 1.0), np.full(N, -30.0), objects=cars, governed=False)
    facts = _facts(scene)
    assert facts["lane_change_cluster"]
    cid = facts["lane_change_cluster"][0][1]
    dist = dict(facts["cluster_junction_dist"])[cid]
    assert 2000 <= int(dist) <= 3000  # the changes start about 61-62 m, the polygon at 90 m


def test_claims_without_a_light_and_frame_restriction() -> None:
    has = np.arange(N) % 2 == 0
    scene = _red_light_scene()
    scene.light_claims = {"/perception/traffic_light": light_claims(N, "red", has)}
    facts = _facts(scene)
    assert _frames(facts["claim_light"]) == set(np.flatnonzero(has).tolist())
    frames = np.array([100, 101, 5000])  # 5000: beyond the log, ignored
    some = _facts(scene, frames=frames)
    for name, rows in some.items():
        if SIGNALS[name].args[0] == "F":
            assert _frames(rows) <= {100, 101}, name
    assert _frames(some["lead_stopped"]) == {100, 101}
    assert _frames(some["cross_moving"]) == {100, 101}


@pytest.mark.parametrize("lookahead_s", [1.0, 3.0])
def test_waiting_needs_the_stand_to_last(lookahead_s: float) -> None:
    # the ego stands 2 s at the line, then goes
    x = np.r_[profile_x(60, 28.0, 1.0), np.full(20, 87.0), profile_x(N - 80, 87.0, 5.0)]
    scene = Scene(x, np.zeros(N))
    cfg = AuditConfig()
    cfg = AuditConfig(signals=type(cfg.signals)(lookahead_s=lookahead_s))
    waiting = _frames(_facts(scene, cfg)["ego_waiting"])
    assert bool(waiting) == (lookahead_s < 2.0)


def test_lead_stopped_names_the_front_of_the_queue() -> None:
    """Ego third in a queue: the witness is the car at the stop line, not the one ahead."""
    first = track(1, profile_x(N, 60.0, 10.0, stop_at_x_m=STOP_LINE_X_M - 2.25), np.zeros(N))
    second = track(2, profile_x(N, 50.0, 10.0, stop_at_x_m=STOP_LINE_X_M - 9.0), np.zeros(N))
    scene = Scene(
        profile_x(N, 20.0, 10.0, stop_at_x_m=STOP_LINE_X_M - 15.0),
        np.zeros(N),
        objects=[first, second],
        light_claims={"/labels/traffic_light": light_claims(N, "green")},
    )
    stopped = {int(r[0]): r for r in _facts(scene)["lead_stopped"]}
    late = [stopped[f] for f in range(150, N) if f in stopped]
    assert late and {r[1] for r in late} == {1}
    assert all(abs(int(r[2])) <= 5 for r in late)


def test_a_gap_ends_the_queue() -> None:
    """A car standing 30 m ahead of the ego's lead is no part of its queue."""
    far = track(1, profile_x(N, 60.0, 10.0, stop_at_x_m=STOP_LINE_X_M - 2.25), np.zeros(N))
    near = track(2, profile_x(N, 40.0, 10.0, stop_at_x_m=STOP_LINE_X_M - 40.0), np.zeros(N))
    scene = Scene(
        profile_x(N, 20.0, 10.0, stop_at_x_m=STOP_LINE_X_M - 47.0),
        np.zeros(N),
        objects=[far, near],
        light_claims={"/labels/traffic_light": light_claims(N, "green")},
    )
    stopped = {int(r[0]): r for r in _facts(scene)["lead_stopped"]}
    late = [stopped[f] for f in range(200, N) if f in stopped]
    assert late and {r[1] for r in late} == {2}


def test_claim_light_soon_marks_the_frames_before_a_change() -> None:
    claims = light_claims(N, "red")
    claims.loc[claims["frame"] >= 100, "state"] = "green"
    scene = Scene(
        profile_x(N, 20.0, 10.0), np.zeros(N), light_claims={"/labels/traffic_light": claims}
    )
    soon = _facts(scene)["claim_light_soon"]
    # settle time 0.5 s at 10 Hz: frames 95..99 see the change to green coming
    assert sorted(soon) == [(f, "/labels/traffic_light", "green") for f in range(95, 100)]


def test_a_flickering_claim_is_not_a_turning_light() -> None:
    claims = light_claims(N, "green")
    claims.loc[claims["frame"].isin([100, 101, 150]), "state"] = "red"  # a noisy model
    scene = Scene(
        profile_x(N, 20.0, 10.0), np.zeros(N), light_claims={"/labels/traffic_light": claims}
    )
    assert _facts(scene)["claim_light_soon"] == []


def test_a_green_cut_short_by_a_wrong_red_still_turns_yellow() -> None:
    """Green, a wrong red (frames 100-119), green again for 0.5 s, then a lasting yellow: the
    short green's frames see the yellow coming (random5 tl_11001); the short green itself is
    no turn to green from the red (it does not last)."""
    claims = light_claims(N, "green")
    claims.loc[claims["frame"].between(100, 119), "state"] = "red"
    claims.loc[claims["frame"] >= 125, "state"] = "yellow"
    scene = Scene(
        profile_x(N, 20.0, 10.0), np.zeros(N), light_claims={"/labels/traffic_light": claims}
    )
    soon = sorted(_facts(scene)["claim_light_soon"])
    assert [r for r in soon if r[2] == "yellow"] == [
        (f, "/labels/traffic_light", "yellow") for f in range(120, 125)
    ]
    assert [r for r in soon if r[2] == "green"] == []


def test_a_short_first_claim_on_entering_the_light_can_still_turn() -> None:
    """Red for 3 frames as the ego comes in reach of the light, then a lasting green."""
    has = np.arange(N) >= 100
    claims = light_claims(N, "green", has_light=has)
    claims.loc[claims["frame"].between(100, 102), "state"] = "red"
    scene = Scene(
        profile_x(N, 20.0, 10.0), np.zeros(N), light_claims={"/labels/traffic_light": claims}
    )
    soon = _facts(scene)["claim_light_soon"]
    assert sorted(soon) == [(f, "/labels/traffic_light", "green") for f in range(100, 103)]


def test_ego_stopping_marks_the_braking_before_the_wait() -> None:
    facts = _facts(_red_light_scene())
    stopping = {int(r[0]): int(r[1]) for r in facts["ego_stopping"]}
    waiting = {int(r[0]) for r in facts["ego_waiting"]}
    assert stopping and max(stopping) < min(waiting)
    assert set(stopping.values()) == {1000}  # it stands 10 m before the line
    assert not _facts(_free_flow_scene())["ego_stopping"]


@pytest.mark.parametrize("n", [1, 2, 3])
def test_a_log_shorter_than_the_settle_time_has_no_coming_change(n: int) -> None:
    """A log cut down to a few frames (fewer than the 5 frames looked ahead) once raised a
    broadcasting error here."""
    claims = light_claims(n, "red")
    claims.loc[claims["frame"] >= 1, "state"] = "green"
    scene = Scene(
        profile_x(n, 20.0, 10.0), np.zeros(n), light_claims={"/labels/traffic_light": claims}
    )
    assert isinstance(_facts(scene)["claim_light_soon"], list)
