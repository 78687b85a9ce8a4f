"""Incident-level scoring against hand-made manifests: matches, FP, FN, evidence=false."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest

from audit.errors import EvaluationError
from audit.scoring.incidents import EVAL_COLUMNS, match_findings, score_findings
from audit.scoring.manifest import MANIFEST_COLUMNS, read_manifest
from audit.scoring.write import write_eval
from datalog.findings import Finding
from reports import BagReport, load, write_reports

TL = "/labels/traffic_light"
OBJ = "/labels/objects"


def _f(rule: str, source: str, first: int, last: int, bag: str = "b") -> Finding:
    return Finding(
        bag, rule, source, first, last, first * 10**8, last * 10**8, "green", "red", 0.9, "x"
    )


def _manifest(rows: list[tuple[str, str, int, int, bool]]) -> pd.DataFrame:
    return pd.DataFrame(
        [
            {
                "kind": kind,
                "source": source,
                "start_ns": first * 10**8,
                "end_ns": last * 10**8,
                "first_frame": first,
                "last_frame": last,
                "evidence": "true" if evidence else "false",
            }
            for kind, source, first, last, evidence in rows
        ],
        columns=list(MANIFEST_COLUMNS),
    )


def _row(table: pd.DataFrame, pack: str, source: str) -> dict[str, object]:
    sel = table[(table["pack"] == pack) & (table["source"] == source)]
    assert len(sel) == 1
    return dict(sel.iloc[0])


def test_match_needs_source_pack_and_overlap() -> None:
    manifest = _manifest([("traffic_light_flip", TL, 100, 120, True)])
    findings = [
        _f("traffic_light.red_by_lead", TL, 110, 130),  # overlaps
        _f("traffic_light.red_by_lead", "/perception/traffic_light", 110, 130),  # other source
        _f("obstacle.cluster", TL, 110, 130),  # wrong pack for the kind
        _f("traffic_light.red_by_lead", TL, 121, 125),  # just after the error
        _f("traffic_lightx.rule", TL, 100, 120),  # a prefix is not the pack
    ]
    assert match_findings(findings, manifest) == [(0, 0)]
    assert match_findings(findings, manifest, tolerance_frames=1) == [(0, 0), (3, 0)]


def test_scores_tp_fp_fn_and_evidence_false() -> None:
    manifest = _manifest(
        [
            ("traffic_light_flip", TL, 100, 120, True),  # found
            ("traffic_light_flip", TL, 300, 320, True),  # missed -> FN
            ("traffic_light_flip", TL, 500, 520, False),  # found, but no evidence
            ("traffic_light_flip", TL, 700, 720, False),  # missed, no evidence: not an FN
            ("obstacle_missing", OBJ, 50, 90, True),  # found by two findings
        ]
    )
    findings = [
        _f("traffic_light.red_by_lead", TL, 105, 115),
        _f("traffic_light.red_by_cross", TL, 900, 910),  # matches nothing -> FP
        _f("traffic_light.red_by_lead", TL, 510, 512),  # excused, not FP
        _f("obstacle.cluster", OBJ, 40, 60),
        _f("obstacle.cluster", OBJ, 80, 95),
    ]
    table = score_findings(findings, manifest)
    assert tuple(table.columns) == EVAL_COLUMNS
    tl = _row(table, "traffic_light", TL)
    assert (tl["tp"], tl["fp"], tl["fn"], tl["excused"]) == (1, 1, 1, 1)
    assert (tl["errors"], tl["errors_evidence"], tl["detected"], tl["findings"]) == (4, 2, 2, 3)
    assert tl["precision"] == pytest.approx(0.5)
    assert tl["recall"] == pytest.approx(0.5)
    assert tl["recall_all"] == pytest.approx(0.5)
    ob = _row(table, "obstacle", OBJ)
    assert (ob["tp"], ob["fp"], ob["fn"], ob["findings"]) == (1, 0, 0, 2)
    assert ob["precision"] == 1.0 and ob["recall"] == 1.0
    total = _row(table, "traffic_light", "(all)")
    assert (total["tp"], total["fp"], total["fn"]) == (1, 1, 1)


def test_findings_on_a_clean_source_are_all_fp_and_recall_is_nan() -> None:
    table = score_findings([_f("traffic_light.r", TL, 1, 2)], _manifest([]))
    row = _row(table, "traffic_light", TL)
    assert (row["tp"], row["fp"], row["fn"]) == (0, 1, 0)
    assert row["precision"] == 0.0
    assert math.isnan(float(str(row["recall"])))


def test_skipped_sources_are_neither_scored_nor_counted_as_false_alarms() -> None:
    manifest = _manifest([("traffic_light_flip", TL, 100, 120, True)])
    findings = [_f("traffic_light.r", TL, 100, 110), _f("traffic_light.r", "offline/x", 5, 9)]
    kept = score_findings(findings, manifest, skip_sources=("offline/x",))
    assert set(kept["source"]) == {TL, "(all)"}
    total = _row(kept, "traffic_light", "(all)")
    assert (total["tp"], total["fp"], total["findings"], total["precision"]) == (1, 0, 1, 1.0)
    unskipped = _row(score_findings(findings, manifest), "traffic_light", "(all)")
    assert (unskipped["fp"], unskipped["findings"]) == (1, 2)


def test_manifest_bag_column_restricts_matches() -> None:
    manifest = _manifest([("traffic_light_flip", TL, 0, 10, True)]).assign(bag="b2")
    findings = [_f("traffic_light.r", TL, 0, 10, bag="b1"), _f("traffic_light.r", TL, 0, 10, "b2")]
    assert match_findings(findings, manifest) == [(1, 0)]


def test_scores_a_loaded_findings_table(tmp_path: Path) -> None:
    findings = [_f("traffic_light.red_by_lead", TL, 105, 115)]
    write_reports(tmp_path, BagReport("b", "b.bag", findings), ["csv"])
    manifest = _manifest([("traffic_light_flip", TL, 100, 120, True)])
    table = score_findings(load(tmp_path), manifest)
    assert _row(table, "traffic_light", TL)["tp"] == 1


def test_read_manifest_and_its_errors(tmp_path: Path) -> None:
    path = tmp_path / "manifest.csv"
    _manifest([("obstacle_missing", OBJ, 5, 9, False)]).to_csv(path, index=False)
    man = read_manifest(path)
    assert man["evidence"].dtype == bool and not man["evidence"][0]
    assert man["first_frame"].dtype == "int64"
    _manifest([("stop_sign_flip", OBJ, 5, 9, True)]).to_csv(path, index=False)
    with pytest.raises(EvaluationError, match=r"manifest\.csv.*unknown kind"):
        read_manifest(path)
    path.write_text("kind,source\n", encoding="utf-8")
    with pytest.raises(EvaluationError, match="missing columns"):
        read_manifest(path)
    bad = _manifest([("obstacle_missing", OBJ, 5, 9, True)]).assign(evidence="maybe")
    bad.to_csv(path, index=False)
    with pytest.raises(EvaluationError, match="evidence must be true or false"):
        read_manifest(path)
    path.write_text(",".join(MANIFEST_COLUMNS) + "\n", encoding="utf-8")
    assert len(read_manifest(path)) == 0  # a clean log: no injected errors
    with pytest.raises(EvaluationError, match="not found"):
        read_manifest(tmp_path / "none.csv")
    for change, needle in (
        ({"first_frame": -5}, "a negative first_frame"),
        ({"last_frame": 2}, "last_frame < first_frame"),
        ({"end_ns": 0}, "end_ns < start_ns"),
    ):
        _manifest([("obstacle_missing", OBJ, 5, 9, True)]).assign(**change).to_csv(
            path, index=False
        )
        with pytest.raises(EvaluationError, match=needle):
            read_manifest(path)


def test_write_eval_writes_csv_and_markdown(tmp_path: Path) -> None:
    manifest = _manifest([("traffic_light_flip", TL, 100, 120, True)])
    table = score_findings([_f("traffic_light.r", TL, 100, 101)], manifest)
    paths = write_eval(tmp_path / "eval", table)
    assert [p.name for p in paths] == ["eval.csv", "eval.md"]
    back = pd.read_csv(paths[0])
    assert list(back.columns) == list(EVAL_COLUMNS)
    assert back["tp"].tolist() == table["tp"].tolist()
    md = paths[1].read_text(encoding="utf-8")
    assert "| traffic_light | /labels/traffic_light | 1 | 1 | 1 | 1 | 0 | 0 |" in md
    assert sorted(p.name for p in (tmp_path / "eval").iterdir()) == ["eval.csv", "eval.md"]
