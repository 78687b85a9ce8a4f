"""obstacle pack: the default and each exception, on hand-written facts."""

from __future__ import annotations

import pytest
from test_rules_facts import Facts, frames, merge

from datalog import RulePack, load_pack, reason

DETECTIONS = "/perception/objects"
LABELS = "/labels/objects"


@pytest.fixture(scope="module")
def pack() -> RulePack:
    return load_pack("obstacle")


def swerve_scene(members: int = 4) -> Facts:
    """Cluster 7 changes lanes left in frames 50..59, 80 m from the nearest junction; all
    its members came from one lane and nobody drives on in it."""
    return {
        "object_source": [(DETECTIONS,), (LABELS,)],
        "lane_change_cluster": [(f, 7, "change_lane_left", members) for f in frames(50, 59)],
        "cluster_junction_dist": [(7, 8000)],
        "region_observed": [(f, 7) for f in frames(50, 59)],
        "swerve_same_lane": [(7, members)],
    }


def fired(pack: RulePack, facts: Facts) -> set[tuple[str, int]]:
    return {(v.source, v.frame) for v in reason(facts, [pack]).violations()}


def test_cluster_swerving_around_nothing_claimed_is_a_missed_obstacle(pack: RulePack) -> None:
    result = reason(swerve_scene(), [pack])
    assert {(v.source, v.frame) for v in result.violations()} == {
        (s, f) for s in (DETECTIONS, LABELS) for f in frames(50, 59)
    }
    assert {v.support for v in result.violations()} == {(("lane_change_cluster", 7),)}


def test_an_object_claimed_ahead_suppresses_it_for_that_source(pack: RulePack) -> None:
    facts = merge(
        swerve_scene(), {"claimed_object_ahead": [(f, LABELS, 7, 300) for f in frames(50, 59)]}
    )
    assert fired(pack, facts) == {(DETECTIONS, f) for f in frames(50, 59)}


def test_a_junction_nearby_is_an_exception(pack: RulePack) -> None:
    facts = swerve_scene()
    facts["cluster_junction_dist"] = [(7, 1000)]
    assert fired(pack, facts) == set()


def test_a_lane_merge_ahead_is_an_exception(pack: RulePack) -> None:
    assert fired(pack, merge(swerve_scene(), {"merge_ahead": [(7, 5000)]})) == set()
    # a merge far beyond the parameter does not explain the swerve
    assert len(fired(pack, merge(swerve_scene(), {"merge_ahead": [(7, 50000)]}))) == 20


def test_the_ego_swerving_with_the_others_counts_like_any_vehicle(pack: RulePack) -> None:
    # its lane change out of the blocked lane is behaviour like theirs, not an exception
    facts = merge(swerve_scene(), {"ego_in_cluster": [(f, 7) for f in frames(50, 54)]})
    assert fired(pack, facts) == {(s, f) for s in (DETECTIONS, LABELS) for f in frames(50, 59)}


def test_a_lone_lane_change_is_not_collective(pack: RulePack) -> None:
    assert fired(pack, swerve_scene(members=1)) == set()


def test_min_junction_dist_parameter(pack: RulePack) -> None:
    strict = load_pack("obstacle", {"min_junction_dist_cm": 9000})
    assert fired(strict, swerve_scene()) == set()


def test_no_lane_changes_gives_no_findings(pack: RulePack) -> None:
    facts = swerve_scene()
    facts["lane_change_cluster"] = []
    assert fired(pack, facts) == set()


def test_a_region_beyond_the_sensor_range_is_an_exception(pack: RulePack) -> None:
    facts = swerve_scene()
    facts["region_observed"] = [(f, 7) for f in frames(56, 59)]  # the ego comes in range late
    assert fired(pack, facts) == {(s, f) for s in (DETECTIONS, LABELS) for f in frames(56, 59)}


def test_members_from_different_lanes_are_an_exception(pack: RulePack) -> None:
    facts = swerve_scene()
    facts["swerve_same_lane"] = [(7, 1)]  # of 4 members, no two came from one lane
    assert fired(pack, facts) == set()
    facts["swerve_same_lane"] = []  # no swerve signature computed: no evidence of a spread
    assert len(fired(pack, facts)) == 20


def test_two_members_from_one_lane_are_enough(pack: RulePack) -> None:
    facts = swerve_scene()
    facts["swerve_same_lane"] = [(7, 2)]
    assert len(fired(pack, facts)) == 20
    strict = load_pack("obstacle", {"min_cluster_members": 3})
    assert fired(strict, facts) == set()


def test_traffic_driving_on_in_the_vacated_lane_is_an_exception(pack: RulePack) -> None:
    assert fired(pack, merge(swerve_scene(), {"swerve_lane_used": [(7, 31)]})) == set()
    # through traffic on another cluster's lane explains nothing about this one
    assert len(fired(pack, merge(swerve_scene(), {"swerve_lane_used": [(8, 31)]}))) == 20


def test_a_lane_nobody_is_seen_to_rejoin_is_an_exception(pack: RulePack) -> None:
    # without traffic returning past it, no stretch is known where an obstacle would stand
    facts = merge(swerve_scene(), {"swerve_open_ended": [(7,)]})
    assert fired(pack, facts) == set()
    # another swerve's open end says nothing about this one
    facts = merge(swerve_scene(), {"swerve_open_ended": [(8,)]})
    assert len(fired(pack, facts)) == 20
