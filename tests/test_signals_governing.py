"""The governing light where no trigger volume holds the ego: the claim names its light, the
junction polygon gives the stop line; and the claim's own state when the ego crosses."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_signals_builder import LIGHT_ID, STOP_LINE_X_M, Scene, light_claims, profile_x, track

from audit.config import AuditConfig
from audit.ingest.geometry import governing_table, lights_table
from audit.ingest.tables import LogTables
from audit.signals import build_clusters, build_events, build_facts
from audit.signals.governing import light_junctions, ray_distance_m
from datalog import load_pack, reason

N = 300
LABELS = "/labels/traffic_light"
JUNCTION_ENTRY_X_M = 90.0  # the builder's junction polygon starts here


def _carla_light(volume: bool = True) -> dict[int, tuple[float, ...]]:
    """CARLA's layout: the head on a pole at the kerb 1 m past the line, its trigger volume a
    3 m deep box across both lanes just before the line (or no volume at all)."""
    size = (3.0, 8.0) if volume else (0.0, 0.0)
    # pose (89, -5), yaw 0; the volume's centre (86.5, 0) in the light's frame is (-2.5, 5)
    return {LIGHT_ID: (89.0, -5.0, 0.0, 0.0, 0.0, 1.0, -2.5, 5.0, *size)}


def _with_lights(scene: Scene, lights: dict[int, tuple[float, ...]]) -> LogTables:
    tables = scene.tables()
    table = lights_table(lights)
    return dataclasses.replace(tables, lights=table, governing=governing_table(tables.ego, table))


def _facts(tables: LogTables) -> dict[str, list[tuple[int | str, ...]]]:
    cfg = AuditConfig()
    events = build_events(tables, cfg.signals)
    clusters = build_clusters(events, tables, cfg.clusters)
    return build_facts(tables, events, clusters, cfg.signals)


def _queue_scene(claim: str) -> Scene:
    """The ego stands 12 m before the junction, behind a lead whose front is on the line."""
    lead = track(1, profile_x(N, 40.0, 10.0, stop_at_x_m=STOP_LINE_X_M - 2.25), np.zeros(N))
    return Scene(
        profile_x(N, 20.0, 10.0, stop_at_x_m=78.0),
        np.zeros(N),
        objects=[lead],
        light_claims={LABELS: light_claims(N, claim)},
    )


@pytest.mark.parametrize("volume", [True, False], ids=["thin-volume", "no-volume"])
def test_claimed_light_governs_a_queued_ego_outside_any_volume(volume: bool) -> None:
    tables = _with_lights(_queue_scene("green"), _carla_light(volume))
    assert not (tables.governing["light_id"].to_numpy() != 0)[100:].any()  # no volume holds it
    facts = _facts(tables)
    governed = {int(r[0]): r for r in facts["governed"]}
    assert set(range(100, N)) <= set(governed)
    # the stop line is where the ego's heading enters the junction polygon: 12 m ahead
    assert {r[1:] for f, r in governed.items() if f >= 100} == {(LIGHT_ID, 1200)}
    assert {int(r[0]) for r in facts["ego_waiting"]} >= set(range(100, N))
    found = reason(facts, [load_pack("traffic_light")]).violations()
    assert {v.rule_id for v in found} == {"traffic_light.green_contradicted"}
    assert {v.frame for v in found} >= set(range(100, N))


def test_a_correct_claim_outside_the_volume_is_not_contradicted() -> None:
    facts = _facts(_with_lights(_queue_scene("red"), _carla_light()))
    assert reason(facts, [load_pack("traffic_light")]).violations() == []


def test_claimed_light_far_from_the_ego_path_governs_nothing() -> None:
    # the ego drives past the junction 30 m to its side: the light the claim names is not its
    scene = Scene(
        profile_x(N, 20.0, 10.0),
        np.full(N, 30.0),
        light_claims={LABELS: light_claims(N, "green")},
    )
    facts = _facts(_with_lights(scene, _carla_light()))
    assert facts["governed"] == []


def test_claimed_light_governs_only_within_the_approach_limit() -> None:
    scene = _queue_scene("green")
    scene.ego_x_m = profile_x(N, -60.0, 10.0, stop_at_x_m=78.0)
    facts = _facts(_with_lights(scene, _carla_light(volume=False)))
    dists = [int(r[2]) for r in facts["governed"]]
    assert dists and max(dists) <= 6000
    first = min(int(r[0]) for r in facts["governed"])
    assert first == 90  # x = 30: 60 m before the junction at 10 m/s from x = -60


def test_light_junction_is_the_polygon_nearest_its_volume_or_pose() -> None:
    tables = _with_lights(_queue_scene("green"), _carla_light())
    assert light_junctions(tables.lights, tables.junctions) == {LIGHT_ID: 3}
    tables = _with_lights(_queue_scene("green"), _carla_light(volume=False))
    assert light_junctions(tables.lights, tables.junctions) == {LIGHT_ID: 3}


def test_ray_distance_to_a_polygon() -> None:
    square = np.array([[90.0, -10.0], [110.0, -10.0], [110.0, 10.0], [90.0, 10.0]])
    x = np.array([50.0, 100.0, 50.0, 120.0])
    y = np.array([0.0, 0.0, 30.0, 0.0])
    d = ray_distance_m(x, y, np.zeros(4), square)
    assert d[0] == pytest.approx(40.0) and d[1] == 0.0
    assert np.isnan(d[2]) and np.isnan(d[3])


def _approach(mode: str) -> np.ndarray:
    """x of an ego driving east at 10 m/s from x = 30. "stopping": it brakes at 2 m/s^2 from
    28 m before the stop line (on course to stand 3 m before it) until 5 m before it, at about
    3 m/s, where the light turns, then speeds up again at 1.5 m/s^2. "slowing": the same
    braking, then it keeps 3 m/s through the junction (slowing for a turn). "cruising": 10 m/s
    throughout. It never stands."""
    x, v, out = 30.0, 10.0, []
    for _ in range(N):
        out.append(x)
        if mode != "cruising" and STOP_LINE_X_M - 28.0 <= x < STOP_LINE_X_M - 5.0:
            v = max(v - 2.0 * 0.1, 1.0)
        elif mode == "stopping" and x >= STOP_LINE_X_M - 5.0:
            v = min(v + 1.5 * 0.1, 10.0)
        x += v * 0.1
    return np.array(out)


@pytest.mark.parametrize("mode", ["stopping", "slowing", "cruising"])
def test_claim_turning_green_before_the_crossing(mode: str) -> None:
    x = _approach(mode)
    # the claim turns green 5 m before the line, where the braking ego stops braking
    turn = int(np.argmax(x >= STOP_LINE_X_M - 5.0))
    claims = light_claims(N, "red")
    claims.loc[claims["frame"] >= turn, "state"] = "green"
    scene = Scene(x, np.zeros(N), light_claims={LABELS: claims})
    facts = _facts(scene.tables())
    proceeds = {int(r[0]) for r in facts["ego_proceeds"]}
    turned = {int(r[0]): str(r[2]) for r in facts["claim_turns_in_time"]}
    found = {v.frame for v in reason(facts, [load_pack("traffic_light")]).violations()}
    assert {f for f in proceeds if f < turn}
    if mode != "cruising":
        # it braked for the red (stopping, or slowing to the speed it takes through the
        # junction): when the claim turned green it could still stop, and it had not sped up
        assert set(turned) == {f for f in proceeds if f < turn}
        assert set(turned.values()) == {"green"}
        assert found == set()
    else:
        # cruising: it never reacted to the claimed red, and 5 m before the line at 10 m/s it
        # could no longer stop when the claim turned
        assert turned == {}
        assert found and found <= set(range(turn))


def test_a_red_claim_that_begins_too_close_to_stop_is_the_dilemma_zone() -> None:
    # 16 m/s towards the line; the claim turns red (from yellow) 10 m before it, where stopping
    # would take 16^2 / (2 * 12) = 10.7 m/s^2; the ego goes on, as drivers do
    x = 20.0 + np.arange(N) * 1.6
    at = int(np.argmax(x >= STOP_LINE_X_M - 10.0))
    claims = light_claims(N, "yellow")
    claims.loc[claims["frame"] >= at, "state"] = "red"
    facts = _facts(Scene(x, np.zeros(N), light_claims={LABELS: claims}).tables())
    unstoppable = {int(r[0]) for r in facts["claim_red_unstoppable"]}
    assert {f for f in range(at, N) if STOP_LINE_X_M - x[f] >= 0} <= unstoppable
    assert reason(facts, [load_pack("traffic_light")]).violations() == []
    # the same red beginning 50 m before the line (2.6 m/s^2 to stop) is not excused
    early = int(np.argmax(x >= STOP_LINE_X_M - 50.0))
    claims.loc[claims["frame"] >= early, "state"] = "red"
    facts = _facts(Scene(x, np.zeros(N), light_claims={LABELS: claims}).tables())
    assert facts["claim_red_unstoppable"] == []
    assert reason(facts, [load_pack("traffic_light")]).violations()


def test_a_red_straight_after_green_is_never_the_dilemma_zone() -> None:
    x = 20.0 + np.arange(N) * 1.6
    at = int(np.argmax(x >= STOP_LINE_X_M - 10.0))
    claims = light_claims(N, "green")
    claims.loc[claims["frame"] >= at, "state"] = "red"
    facts = _facts(Scene(x, np.zeros(N), light_claims={LABELS: claims}).tables())
    assert facts["claim_red_unstoppable"] == []


def test_an_ego_pulling_away_from_a_queue_proceeds_before_it_is_fast() -> None:
    # the ego stands 10 m before the line, then pulls away at 1.5 m/s^2 behind its lead and
    # crosses without stopping: it proceeds from its first moving frame, not from 2 m/s on
    t = np.arange(N) * 0.1
    go = np.clip(t - 5.0, 0.0, None)
    ego_x = 78.0 + 0.75 * go**2
    lead_x = STOP_LINE_X_M - 2.25 + 0.75 * go**2
    lead = track(1, lead_x, np.zeros(N))
    scene = Scene(ego_x, np.zeros(N), objects=[lead], light_claims={LABELS: light_claims(N, "red")})
    facts = _facts(scene.tables())
    speed = np.gradient(ego_x) / 0.1
    proceeds = {int(r[0]) for r in facts["ego_proceeds"]}
    slow = {f for f in proceeds if speed[f] < 2.0}
    assert slow and min(slow) <= 57  # moving (0.5 m/s) from frame 54 on, 2 m/s only at 64
    found = {v.frame for v in reason(facts, [load_pack("traffic_light")]).violations()}
    assert slow <= found


@pytest.mark.parametrize("turn_after_s", [1.0, 3.0])
def test_pulling_away_as_the_claim_turns_green_is_held_by_the_red(turn_after_s: float) -> None:
    # the ego stands 10 m before the line under a red claim and pulls away at 1.5 m/s^2 at
    # t = 5 s; the claim turns green turn_after_s later, before the ego reaches the line.
    # Pulling away 1 s before the change is anticipation; 3 s before it, the red held nothing
    t = np.arange(N) * 0.1
    ego_x = 78.0 + 0.75 * np.clip(t - 5.0, 0.0, None) ** 2
    claims = light_claims(N, "red")
    turn = 50 + round(turn_after_s * 10)
    claims.loc[claims["frame"] >= turn, "state"] = "green"
    facts = _facts(Scene(ego_x, np.zeros(N), light_claims={LABELS: claims}).tables())
    held = {int(r[0]) for r in facts["claim_turns_in_time"]}
    found = {v.frame for v in reason(facts, [load_pack("traffic_light")]).violations()}
    if turn_after_s == 1.0:
        assert held and found == set()
    else:
        assert found and found <= set(range(50, turn))
        assert held == set()


@pytest.mark.parametrize("dropped", [False, True], ids=["seen", "one-frame-dropped"])
def test_a_road_user_standing_in_the_junction_blocks_the_way(dropped: bool) -> None:
    # a car stands inside the junction, 6 m past the line in the ego's corridor; the ego stops
    # first at the line behind it while the (correct) claim says green: nothing infers red
    stuck = track(5, np.full(N, STOP_LINE_X_M + 8.0), np.zeros(N), heading_rad=0.6)
    if dropped:  # the tracker loses it for one frame
        stuck = stuck[stuck["frame"] != 150]
    scene = Scene(
        profile_x(N, 20.0, 10.0, stop_at_x_m=STOP_LINE_X_M - 4.0),
        np.zeros(N),
        objects=[stuck],
        light_claims={LABELS: light_claims(N, "green")},
    )
    facts = _facts(scene.tables())
    blocked = {int(r[0]) for r in facts["junction_blocked"]}
    waiting = {int(r[0]) for r in facts["ego_waiting"]}
    assert waiting and waiting <= blocked
    assert reason(facts, [load_pack("traffic_light")]).violations() == []


def test_road_user_speeds_are_median_filtered_before_standing() -> None:
    from audit.signals.tracks import median_speed

    rng = np.random.default_rng(3)
    noisy = np.abs(rng.normal(0.0, 0.3, 400))  # a standing car under 0.3 m/s speed noise
    segment = np.zeros(400, dtype=np.int64)
    assert (noisy >= 0.5).sum() > 10
    assert (median_speed(noisy, segment, 5) >= 0.5).sum() < (noisy >= 0.5).sum() / 4
    # the window never reaches into the next segment
    two = np.r_[np.zeros(10), np.full(10, 9.0)]
    seg = np.r_[np.zeros(10, dtype=np.int64), np.ones(10, dtype=np.int64)]
    assert np.array_equal(median_speed(two, seg, 5), two)


def _brake_then_speed_up() -> np.ndarray:
    """x of an ego at 11 m/s that brakes at 4 m/s^2 for 0.5 s from 17 m before the line, then
    speeds up at 1.5 m/s^2 and drives through (tl_4001 of the robustness matrix, seed 4001)."""
    x, v, braked, out = 20.0, 11.0, 0, []
    for _ in range(N):
        out.append(x)
        if x >= STOP_LINE_X_M - 17.0 and braked < 5:
            v, braked = v - 0.4, braked + 1
        elif braked >= 5:
            v = min(v + 0.15, 14.0)
        x += v * 0.1
    return np.array(out)


@pytest.mark.parametrize(
    "turn", ["as_it_stops_braking", "while_it_speeds_up", "after_it_could_not"]
)
def test_speeding_up_under_the_red_is_not_being_held_by_it(turn: str) -> None:
    # the claim says red while the ego brakes briefly and speeds up again; it turns green at the
    # ego's slowest (it stopped braking as the change came: held), 0.3 s into its speeding up
    # (still able to stop, but it accelerated towards a red it was shown), or 3 m before the
    # line, after the frame from which the ego could no longer stop at 5 m/s^2
    x = _brake_then_speed_up()
    v = np.gradient(x) / 0.1
    d = STOP_LINE_X_M - x
    speeding = int(np.argmax((x >= STOP_LINE_X_M - 17.0) & (np.diff(v, prepend=v[0]) > 0.05)))
    at = {
        "as_it_stops_braking": speeding - 1,
        "while_it_speeds_up": speeding + 3,
        "after_it_could_not": int(np.argmax(d <= 3.0)),
    }[turn]
    committed = v**2 / (2.0 * (d + 2.0)) > 5.0  # 2 m: STOP_LINE_OVERSHOOT_M
    assert committed[at] == (turn == "after_it_could_not")
    claims = light_claims(N, "red")
    claims.loc[claims["frame"] >= at, "state"] = "green"
    facts = _facts(Scene(x, np.zeros(N), light_claims={LABELS: claims}).tables())
    held = {int(r[0]) for r in facts["claim_turns_in_time"]}
    found = {v.frame for v in reason(facts, [load_pack("traffic_light")]).violations()}
    if turn == "as_it_stops_braking":
        assert held and found == set()
    else:
        assert held == set()
        assert found and found <= set(range(at))


def test_braking_up_to_the_turn_and_speeding_up_after_it_is_held_by_the_red() -> None:
    # 14.8 m/s; the red shows 29 m before the line (stopping takes 3.8 m/s^2, more than a
    # comfortable 3.0), the ego brakes at 4.5 m/s^2 for 0.6 s, the claim turns green at its
    # slowest and it speeds up again at once (drivers=krauss, tl_8004 of matrix4, frame 224).
    # Braking up to the turn is braking, though the 0.3 s after it shows the speed rising
    x, v, out, turn = 20.0, 14.8, [], -1
    red_from = -1
    for k in range(N):
        out.append(x)
        d = STOP_LINE_X_M - x
        if red_from < 0 and d <= 29.0:
            red_from = k
        if red_from >= 0 and k < red_from + 6:
            v -= 0.45
        elif red_from >= 0:
            turn = red_from + 6 if turn < 0 else turn
            v = min(v + 0.15, 14.8)
        x += v * 0.1
    claims = light_claims(N, "red")
    claims.loc[claims["frame"] >= turn, "state"] = "green"
    claims = claims[claims["frame"] >= red_from]  # the claim begins 29 m out
    facts = _facts(Scene(np.array(out), np.zeros(N), light_claims={LABELS: claims}).tables())
    held = {int(r[0]) for r in facts["claim_turns_in_time"]}
    found = {v.frame for v in reason(facts, [load_pack("traffic_light")]).violations()}
    assert found == set()
    assert {
        f for f in range(red_from, turn) if f in {int(r[0]) for r in facts["ego_proceeds"]}
    } <= held
