"""traffic_light pack: one test per default and per exception, on hand-written facts."""

from __future__ import annotations

import pytest
from test_rules_facts import LABELS, Facts, frames, green_scene, merge, red_queue_scene

from datalog import RulePack, load_pack, reason

GREEN = "traffic_light.green_contradicted"
RED = "traffic_light.red_contradicted"


@pytest.fixture(scope="module")
def pack() -> RulePack:
    return load_pack("traffic_light")


def fired(pack: RulePack, facts: Facts) -> dict[str, set[int]]:
    out: dict[str, set[int]] = {}
    for v in reason(facts, [pack]).violations():
        out.setdefault(v.rule_id, set()).add(v.frame)
    return out


def test_green_claim_during_queue_at_red_is_contradicted(pack: RulePack) -> None:
    result = reason(red_queue_scene(10, 19), [pack])
    assert {v.frame for v in result.violations()} == set(frames(10, 19))
    assert {v.support for v in result.violations()} == {(("red_queue", 17),)}
    assert set(result.inferred_light().values()) == {"red"}


def test_queue_ending_short_of_the_stop_line_is_an_exception(pack: RulePack) -> None:
    facts = red_queue_scene()
    facts["lead_stopped"] = [(f, 17, 1500) for f in frames(10, 19)]  # 15 m short of the line
    assert fired(pack, facts) == {}


def test_lead_waiting_deep_inside_the_junction_is_an_exception(pack: RulePack) -> None:
    facts = red_queue_scene()
    facts["lead_stopped"] = [(f, 17, -900) for f in frames(10, 19)]
    assert fired(pack, facts) == {}


def test_max_lead_gap_parameter_moves_the_threshold(pack: RulePack) -> None:
    facts = red_queue_scene()
    facts["lead_stopped"] = [(f, 17, 1500) for f in frames(10, 19)]
    wide = load_pack("traffic_light", {"max_lead_gap_cm": 2000})
    assert fired(wide, facts) == {GREEN: set(frames(10, 19))}


def test_blocker_ahead_is_an_exception_on_its_frames_only(pack: RulePack) -> None:
    facts = merge(red_queue_scene(), {"blocker_ahead": [(f, 99, 200) for f in frames(10, 14)]})
    assert fired(pack, facts) == {GREEN: set(frames(15, 19))}


def cross_scene(members: int = 5) -> Facts:
    """The ego waits 15 m back (no lead seen) while cross cluster 4 flows through the junction."""
    return {
        "governed": [(f, 5, 1500) for f in frames(30, 39)],
        "ego_waiting": [(f, 1500) for f in frames(30, 39)],
        "cross_flow": [(f, 4, members) for f in frames(30, 39)],
        "claim_light": [(f, LABELS, "green") for f in frames(30, 39)],
    }


def test_cross_flow_while_ego_waits_infers_red(pack: RulePack) -> None:
    result = reason(cross_scene(), [pack])
    assert {v.frame for v in result.violations()} == set(frames(30, 39))
    assert {s for v in result.violations() for s in v.support} == {("red_cross_flow", 4)}


def test_ego_in_the_cross_cluster_is_an_exception(pack: RulePack) -> None:
    facts = merge(cross_scene(), {"ego_in_cluster": [(f, 4) for f in frames(30, 39)]})
    assert fired(pack, facts) == {}


def test_a_single_crossing_vehicle_is_not_a_flow(pack: RulePack) -> None:
    assert fired(pack, cross_scene(members=1)) == {}


@pytest.mark.parametrize("lead", [True, False], ids=["with_lead", "free"])
def test_red_claim_while_everyone_proceeds_is_contradicted(pack: RulePack, lead: bool) -> None:
    result = reason(green_scene(claim="red", lead=lead), [pack])
    assert {v.rule_id for v in result.violations()} == {RED}
    sub = "green_with_lead" if lead else "green_free"
    assert {s[0] for v in result.violations() for s in v.support} == {sub}


def test_moving_cross_traffic_is_an_exception_to_green(pack: RulePack) -> None:
    facts = merge(
        green_scene(claim="red"), {"cross_moving": [(f, 33, 700) for f in frames(10, 12)]}
    )
    assert fired(pack, facts) == {RED: set(frames(13, 19))}


def test_a_stopped_lead_prevents_the_free_green_default(pack: RulePack) -> None:
    facts = merge(
        green_scene(claim="red", lead=False),
        {"lead_stopped": [(f, 8, 2000) for f in frames(10, 19)]},
    )
    assert fired(pack, facts) == {}


@pytest.mark.parametrize("claim", ["yellow", "off", "unknown"])
def test_other_claims_are_never_contradicted(pack: RulePack, claim: str) -> None:
    facts = merge(red_queue_scene(10, 19, claim=claim), green_scene(30, 39, claim=claim))
    result = reason(facts, [pack])
    assert result.violations() == []
    assert result.inferred_light()[10] == "red" and result.inferred_light()[30] == "green"


def test_conflicting_evidence_infers_nothing(pack: RulePack) -> None:
    facts = merge(red_queue_scene(), green_scene(10, 19, claim="green"))
    result = reason(facts, [pack])
    assert result.violations() == []
    assert result.inferred_light() == {}


def test_frames_without_a_governing_light_do_not_count(pack: RulePack) -> None:
    facts = red_queue_scene()
    facts["governed"] = [(f, 5, 300) for f in frames(15, 19)]
    assert fired(pack, facts) == {GREEN: set(frames(15, 19))}


def test_normal_driving_gives_no_violations(pack: RulePack) -> None:
    """Identity: claims that agree with the behaviour (red queue, cross flow, drive-through)."""
    cross = cross_scene(members=4)
    cross["claim_light"] = [(f, LABELS, "red") for f in frames(30, 39)]
    facts = merge(red_queue_scene(0, 29, claim="red"), cross, green_scene(100, 199, claim="green"))
    result = reason(facts, [pack])
    assert result.violations() == []
    assert len(result.inferred_light()) == 140


def first_in_line_scene(dist_cm: int = 350, claim: str = "green") -> Facts:
    """The ego stands 3.5 m before an empty stop line."""
    return {
        "governed": [(f, 5, dist_cm) for f in frames(50, 59)],
        "ego_waiting": [(f, dist_cm) for f in frames(50, 59)],
        "claim_light": [(f, LABELS, claim) for f in frames(50, 59)],
    }


def test_ego_first_at_an_empty_stop_line_infers_red(pack: RulePack) -> None:
    result = reason(first_in_line_scene(), [pack])
    assert {v.frame for v in result.violations()} == set(frames(50, 59))
    assert {s for v in result.violations() for s in v.support} == {("red_first_in_line", 5)}


def test_first_in_line_needs_the_ego_close_to_the_line(pack: RulePack) -> None:
    assert fired(pack, first_in_line_scene(dist_cm=2500)) == {}


def test_a_vehicle_ahead_means_the_ego_is_not_first(pack: RulePack) -> None:
    facts = merge(first_in_line_scene(), {"lead_proceeds": [(f, 8, 500) for f in frames(50, 59)]})
    assert fired(pack, facts) == {}


def test_blocker_explains_waiting_first_in_line(pack: RulePack) -> None:
    facts = merge(first_in_line_scene(), {"blocker_ahead": [(f, 99, 150) for f in frames(50, 54)]})
    assert fired(pack, facts) == {GREEN: set(frames(55, 59))}


def test_claim_about_to_turn_is_an_exception(pack: RulePack) -> None:
    """The light turns green as the ego rolls up: the last red frames are not contradicted."""
    facts = merge(
        green_scene(10, 19, claim="red"),
        {"claim_light_soon": [(f, LABELS, "green") for f in frames(15, 19)]},
    )
    assert fired(pack, facts) == {RED: set(frames(10, 14))}
    # a change to another state (yellow) is no excuse
    facts["claim_light_soon"] = [(f, LABELS, "yellow") for f in frames(15, 19)]
    assert fired(pack, facts) == {RED: set(frames(10, 19))}


def stopping_scene(gap_cm: int = 250) -> Facts:
    """The ego brakes towards an empty stop line and will stand gap_cm before it."""
    return {
        "governed": [(f, 5, 2000 - 100 * (f - 70)) for f in frames(70, 79)],
        "ego_stopping": [(f, gap_cm) for f in frames(70, 79)],
        "claim_light": [(f, LABELS, "green") for f in frames(70, 79)],
    }


def test_ego_braking_to_a_stand_first_at_the_line_infers_red(pack: RulePack) -> None:
    result = reason(stopping_scene(), [pack])
    assert {v.frame for v in result.violations()} == set(frames(70, 79))
    assert {s for v in result.violations() for s in v.support} == {("red_stopping", 5)}


def test_a_green_claim_about_to_turn_yellow_is_an_exception_to_stopping(pack: RulePack) -> None:
    """The ego brakes for the light's yellow (random5 tl_11001, frame 515): the green frames
    within the settle time before the claimed yellow are not contradicted by the braking."""
    facts = merge(
        stopping_scene(), {"claim_light_soon": [(f, LABELS, "yellow") for f in frames(75, 79)]}
    )
    assert fired(pack, facts) == {GREEN: set(frames(70, 74))}


def test_stopping_short_of_the_line_or_behind_a_lead_is_no_evidence(pack: RulePack) -> None:
    assert fired(pack, stopping_scene(gap_cm=2500)) == {}
    facts = merge(stopping_scene(), {"lead_proceeds": [(f, 8, 500) for f in frames(70, 79)]})
    assert fired(pack, facts) == {}


def test_blocker_explains_stopping_first_at_the_line(pack: RulePack) -> None:
    facts = merge(stopping_scene(), {"blocker_ahead": [(f, 99, 150) for f in frames(70, 74)]})
    assert fired(pack, facts) == {GREEN: set(frames(75, 79))}


def test_claim_turning_green_while_the_ego_brakes_for_the_line_is_an_exception(
    pack: RulePack,
) -> None:
    # the ego brakes for the red it is shown, the light turns green as it arrives, and it rolls
    # through: the crossing happened under the claim's own green
    facts = merge(
        green_scene(10, 19, claim="red"),
        {"claim_turns_in_time": [(f, LABELS, "green") for f in frames(10, 19)]},
    )
    assert fired(pack, facts) == {}


def test_claim_turning_to_another_state_while_braking_is_no_exception(pack: RulePack) -> None:
    facts = merge(
        green_scene(10, 19, claim="red"),
        {"claim_turns_in_time": [(f, LABELS, "yellow") for f in frames(10, 19)]},
    )
    assert fired(pack, facts) == {RED: set(frames(10, 19))}


def test_the_turn_exception_is_per_claim_source(pack: RulePack) -> None:
    other = "/perception/traffic_light"
    facts = merge(
        green_scene(10, 19, claim="red"),
        {
            "claim_light": [(f, other, "red") for f in frames(10, 19)],
            "claim_turns_in_time": [(f, other, "green") for f in frames(10, 19)],
        },
    )
    sources = {v.source for v in reason(facts, [pack]).violations()}
    assert sources == {LABELS}


def test_red_that_began_where_the_ego_could_not_stop_is_an_exception(pack: RulePack) -> None:
    # the light turned red with the ego too close to stop: it goes on, as drivers do
    facts = merge(
        green_scene(10, 19, claim="red"),
        {"claim_red_unstoppable": [(f, LABELS) for f in frames(15, 19)]},
    )
    assert fired(pack, facts) == {RED: set(frames(10, 14))}


def test_a_blocked_junction_explains_waiting_first_in_line(pack: RulePack) -> None:
    facts = merge(first_in_line_scene(), {"junction_blocked": [(f, 42) for f in frames(50, 54)]})
    assert fired(pack, facts) == {GREEN: set(frames(55, 59))}


def test_a_blocked_junction_explains_a_standing_queue(pack: RulePack) -> None:
    facts = merge(red_queue_scene(), {"junction_blocked": [(f, 17) for f in frames(10, 19)]})
    assert fired(pack, facts) == {}
