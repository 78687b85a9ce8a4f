"""Incidents, evidence, confidence, explanations, frame verdicts and `explain_rule`."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_rules_facts import LABELS, Facts, frames, merge, red_queue_scene

from datalog import (
    RuleError,
    build_findings,
    explain_rule,
    frame_verdicts,
    list_rules,
    load_pack,
    reason,
)
from datalog.findings import Finding

STAMPS = 1_700_000_000_000_000_000 + np.arange(400, dtype=np.int64) * 100_000_000


def findings_of(facts: Facts, gap_frames: int = 0) -> list[Finding]:
    packs = [load_pack("traffic_light"), load_pack("obstacle")]
    der = reason(facts, packs)
    return build_findings("b.bag", der, STAMPS, facts, packs, gap_frames=gap_frames)


def two_incidents() -> Facts:
    facts = merge(red_queue_scene(120, 141), red_queue_scene(145, 150))
    facts["cross_flow"] = [(f, 4, 5) for f in frames(120, 141)]
    return facts


def test_one_finding_per_run_of_frames() -> None:
    found = findings_of(two_incidents())
    assert [(f.first_frame, f.last_frame) for f in found] == [(120, 141), (145, 150)]
    first = found[0]
    assert first.rule_id == "traffic_light.green_contradicted" and first.source == LABELS
    assert (first.claimed, first.inferred) == ("green", "red")
    assert first.start_ns == int(STAMPS[120]) and first.end_ns == int(STAMPS[141])
    assert first.chain[-1] == "traffic_light.green_contradicted"
    assert set(first.chain[:-1]) == {"traffic_light.red_queue", "traffic_light.red_cross_flow"}


def test_gap_parameter_joins_runs_and_lowers_coverage() -> None:
    found = findings_of(two_incidents(), gap_frames=3)
    assert [(f.first_frame, f.last_frame) for f in found] == [(120, 150)]
    assert found[0].evidence["coverage"] == pytest.approx(28 / 31, abs=1e-4)
    assert found[0].explanation.endswith(" The rule fired on 28 of these 31 frames.")
    assert "The rule fired on" not in findings_of(two_incidents())[0].explanation


def test_evidence_and_explanation_come_from_the_witness_facts() -> None:
    finding = findings_of(two_incidents())[0]
    ev = finding.evidence
    assert ev["lead_track_ids"] == [17] and ev["cross_cluster_ids"] == [4]
    assert ev["ego_dist_m_min"] == 3.0 and ev["lead_dist_m_max"] == 0.5
    assert ev["cluster_members_max"] == 5
    json.dumps(ev)
    text = finding.explanation
    assert text.startswith(
        "Claimed green for light 5 from frame 120 to 141 (12.0 s to 14.1 s into the log), "
        "but the ego waited 3.0 m"
    )
    assert "lead vehicle 17" in text and "cross traffic cluster 4 (5 vehicles)" in text


def test_confidence_grows_with_the_vehicles_behind_it() -> None:
    lead_only = findings_of(red_queue_scene(10, 20))[0].confidence
    with_cluster = findings_of(two_incidents())[0].confidence
    assert lead_only == pytest.approx(0.5)
    assert 0.9 < with_cluster <= 1.0


def test_obstacle_finding_names_the_cluster() -> None:
    facts: Facts = {
        "object_source": [("/perception/objects",)],
        "lane_change_cluster": [(f, 7, "change_lane_left", 4) for f in frames(50, 59)],
        "cluster_junction_dist": [(7, 8000)],
        "region_observed": [(f, 7) for f in frames(50, 59)],
    }
    (finding,) = findings_of(facts)
    assert finding.rule_id == "obstacle.missed_obstacle"
    assert (finding.claimed, finding.inferred) == ("no_obstacle", "obstacle")
    assert "lane-change cluster 7 (4 vehicles, change lane left)" in finding.explanation
    assert finding.evidence["junction_dist_m_min"] == 80.0


def test_frame_verdicts_take_the_logic_wherever_it_infers() -> None:
    facts = merge(red_queue_scene(10, 14, claim="green"), red_queue_scene(15, 19, claim="yellow"))
    facts["claim_light"].append((30, LABELS, "green"))  # nothing inferred there
    der = reason(facts, [load_pack("traffic_light")])
    verdicts = {v.frame: v for v in frame_verdicts(der, facts, STAMPS)}
    assert (verdicts[10].claimed, verdicts[10].inferred, verdicts[10].corrected) == (
        "green",
        "red",
        "red",
    )
    # no rule calls a yellow claim under an inferred red a violation, but where the logic
    # infers a state it wins (issue 15, item 2): frames.csv's corrected is the logic's value
    assert (verdicts[15].inferred, verdicts[15].corrected) == ("red", "red")
    assert (verdicts[30].inferred, verdicts[30].corrected) == ("", "green")
    assert verdicts[10].stamp_ns == int(STAMPS[10])


def test_frames_without_stamps_are_an_error() -> None:
    facts = red_queue_scene(10, 19)
    packs = [load_pack("traffic_light")]
    with pytest.raises(RuleError, match="frame 10 has no time stamp"):
        build_findings("b", reason(facts, packs), STAMPS[:5], facts, packs)


def test_explain_and_list_rules() -> None:
    ids = {r.rule_id for r in list_rules()}
    assert ids == {
        "traffic_light.green_contradicted",
        "traffic_light.red_contradicted",
        "obstacle.missed_obstacle",
    }
    text = explain_rule("traffic_light.green_contradicted")
    assert "ab_queue" in text and "max_lead_gap_cm = 300 cm" in text
    assert "green_contradicted(F, S, Sub, W) <=" in text
    with pytest.raises(RuleError, match="unknown rule"):
        explain_rule("traffic_light.nope")
    # a pack's name alone: the error lists its rules
    with pytest.raises(RuleError, match=r"is a rule pack; .*traffic_light\.green_contradicted"):
        explain_rule("traffic_light")
