"""Findings a person can act on (issue 15, item 4): time into the log, the light id, the
estimated obstacle position, in the explanation and as findings.csv columns, and older
findings.csv files (before those columns) still load."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_rules_facts import Facts, frames, red_queue_scene

from audit.cli import main
from audit.findings import load
from datalog import build_findings, load_pack, reason
from datalog.findings import FINDING_COLUMNS, FINDING_COLUMNS_V1, Finding
from reports import to_findings

ROOT = Path(__file__).resolve().parents[1]
# a log whose clock starts far from zero, 10 Hz
STAMPS = 1_700_000_000_000_000_000 + np.arange(400, dtype=np.int64) * 100_000_000


def findings_of(facts: Facts, stamps: np.ndarray = STAMPS) -> list[Finding]:
    packs = [load_pack("traffic_light"), load_pack("obstacle")]
    return build_findings("b", reason(facts, packs), stamps, facts, packs)


def swerve(at: list[tuple[int | str, ...]]) -> Facts:
    return {
        "object_source": [("/labels/objects",)],
        "lane_change_cluster": [(f, 7, "change_lane_left", 3) for f in frames(50, 59)],
        "cluster_junction_dist": [(7, 8000)],
        "region_observed": [(f, 7) for f in frames(50, 59)],
        "swerve_same_lane": [(7, 3)],
        "swerve_obstacle_at": at,
    }


def test_time_into_the_log_beside_the_stamps() -> None:
    # the first frame's stamp is the origin, whatever the clock
    (finding,) = findings_of(red_queue_scene(154, 170), STAMPS + 123)
    assert (finding.start_s, finding.end_s) == (15.4, 17.0)
    assert finding.start_ns == int(STAMPS[154]) + 123
    assert "(15.4 s to 17.0 s into the log)" in finding.explanation


def test_the_light_id_in_the_text_and_its_column() -> None:
    facts = red_queue_scene(20, 30)
    facts["governed"] = [(f, 42, 300) for f in frames(20, 30)]  # the light the ego faces
    (finding,) = findings_of(facts)
    assert finding.light_id == "42"
    assert finding.explanation.startswith("Claimed green for light 42 from frame 20 to 30")


def test_the_estimated_obstacle_position_in_the_text_and_its_columns() -> None:
    (finding,) = findings_of(swerve([(7, 61310, -14200)]))
    assert (finding.obstacle_x_m, finding.obstacle_y_m) == (613.1, -142.0)
    assert finding.light_id == ""
    assert "estimated at x 613.1 m, y -142.0 m (map frame) in the lane they left" in (
        finding.explanation
    )
    (unknown,) = findings_of(swerve([]))  # no estimate: empty columns, not a made-up place
    assert (unknown.obstacle_x_m, unknown.obstacle_y_m) == (None, None)
    assert "estimated at ?" in unknown.explanation


def test_an_obstacle_finding_of_a_sample_log_marks_where_the_obstacle_stood(
    tmp_path: Path,
) -> None:
    """obstacle_vehicle: a stopped car at (650, 158) m (its manifest), found through the
    lane-change cluster that avoided it; the estimate is the middle of the stretch of its lane
    nobody drove through, so it lies in that lane and within that stretch of the truth."""
    bag = tmp_path / "obstacle_vehicle.bag"
    shutil.copy(ROOT / "sample_bags" / bag.name, bag)
    assert main([str(bag), "--out", str(tmp_path / "out"), "--quiet"]) == 1
    table = load(tmp_path / "out" / "obstacle_vehicle.bag")
    (row,) = table[table["rule_id"] == "obstacle.missed_obstacle"].to_dict("records")
    truth = pd.read_csv(ROOT / "sample_bags" / "obstacle_vehicle.manifest.csv").iloc[0]
    assert abs(row["obstacle_y_m"] - truth["y_m"]) < 1.75  # the lane: half a lane width
    assert abs(row["obstacle_x_m"] - truth["x_m"]) < 50.0
    assert row["light_id"] == ""
    assert row["start_s"] == pytest.approx((row["start_ns"] - 1_700_000_000 * 10**9) / 1e9)
    assert f"({row['start_s']:.1f} s to {row['end_s']:.1f} s into the log)" in row["explanation"]


def test_a_findings_csv_written_before_the_new_columns_still_loads(tmp_path: Path) -> None:
    header = ",".join(FINDING_COLUMNS_V1)
    row = 'b,traffic_light.x,s,1,2,10,20,red,green,0.5,error,e,,"{""light_ids"":[3]}"'
    (tmp_path / "findings.csv").write_text(f"{header}\r\n{row}\r\n", encoding="utf-8")
    table = load(tmp_path)
    assert tuple(table.columns) == FINDING_COLUMNS
    for col in ("start_s", "end_s", "obstacle_x_m", "obstacle_y_m"):
        assert table[col].dtype == "float64" and math.isnan(table[col][0])
    assert isinstance(table["light_id"].dtype, pd.StringDtype) and table["light_id"][0] == ""
    (back,) = to_findings(table)
    assert back.start_s is None and back.obstacle_x_m is None and back.light_id == ""


def test_the_confidence_is_no_chance_of_being_right(tmp_path: Path) -> None:
    """docs/findings.md: the traffic-light findings of the sample bags all score 0.50, and
    every one of them matches an injected error: the score is not a probability."""
    logs = []
    for name in ("town_grid_100", "mixed_town"):
        for suffix in (".bag", ".manifest.csv"):
            shutil.copy(ROOT / "sample_bags" / f"{name}{suffix}", tmp_path)
        logs.append(str(tmp_path / f"{name}.bag"))
    assert main(["eval", *logs, "--out", str(tmp_path / "out"), "--quiet"]) == 0
    table = load(tmp_path / "out")
    lights = table[table["rule_id"].str.startswith("traffic_light.")]
    assert len(lights) == 4 and set(lights["confidence"]) == {0.5}
    scores = pd.read_csv(tmp_path / "out" / "eval.csv")
    (total,) = scores[(scores["bag"] == "(total)") & (scores["pack"] == "traffic_light")].to_dict(
        "records"
    )
    assert total["findings"] == 4 and total["fp"] == 0
