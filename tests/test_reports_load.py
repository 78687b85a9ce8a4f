"""Reading findings.csv back: dtypes, many bag folders, errors, and an exact round-trip."""

from __future__ import annotations

import string
from pathlib import Path

import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import audit.findings
from datalog.findings import FINDING_COLUMNS, Finding
from datalog.vocab import Severity
from reports import BagReport, ReportError, load, to_findings, write_reports


def _finding(bag: str, i: int, severity: Severity = Severity.WARNING) -> Finding:
    return Finding(
        bag=bag,
        rule_id="obstacle.cluster_lane_change",
        source="/labels/objects",
        first_frame=i,
        last_frame=i + 3,
        start_ns=i * 10**9,
        end_ns=(i + 3) * 10**9,
        claimed="no_obstacle",
        inferred="obstacle",
        confidence=0.25 * (i % 4),
        explanation=f"cluster {i}",
        severity=severity,
        chain=("cluster", "no_junction"),
        evidence={"cluster": i},
    )


def test_load_dtypes(tmp_path: Path) -> None:
    findings = [_finding("b1", 0, Severity.ERROR), _finding("b1", 5, Severity.INFO)]
    write_reports(tmp_path, BagReport("b1", "b1.bag", findings), ["csv"])
    table = load(tmp_path / "b1")
    assert tuple(table.columns) == FINDING_COLUMNS
    for col in ("first_frame", "last_frame", "start_ns", "end_ns"):
        assert table[col].dtype == "int64"
    assert table["confidence"].dtype == "float64"
    for col in ("bag", "rule_id", "source", "claimed", "inferred", "explanation"):
        assert isinstance(table[col].dtype, pd.StringDtype)
    assert isinstance(table["severity"].dtype, pd.CategoricalDtype)
    assert table["severity"].cat.ordered
    assert list(table["severity"] >= "warning") == [True, False]
    assert table["chain"][0] == ("cluster", "no_junction")
    assert table["evidence"][1] == {"cluster": 5}


def test_load_parent_folder_concatenates_bags(tmp_path: Path) -> None:
    write_reports(tmp_path, BagReport("a", "a.bag", [_finding("a", 0)]), ["csv"])
    write_reports(tmp_path, BagReport("b", "b.bag", [_finding("b", 1), _finding("b", 2)]), ["csv"])
    (tmp_path / ".b.tmp-xyz").mkdir()  # a stray temporary is not a bag
    table = load(tmp_path)
    assert list(table["bag"]) == ["a", "b", "b"]
    assert isinstance(table["severity"].dtype, pd.CategoricalDtype)
    assert table["first_frame"].dtype == "int64"


def test_audit_findings_load_reads_folders_without_a_store_as_reports_load(
    tmp_path: Path,
) -> None:
    # audit.findings.load reads the findings store where there is one (tests/test_fleet_store.py)
    write_reports(tmp_path, BagReport("a", "a.bag", [_finding("a", 0)]), ["csv"])
    pd.testing.assert_frame_equal(audit.findings.load(tmp_path), load(tmp_path))


def test_load_errors_name_the_path(tmp_path: Path) -> None:
    with pytest.raises(ReportError, match=r"no findings\.csv"):
        load(tmp_path)
    with pytest.raises(ReportError, match="no such"):
        load(tmp_path / "missing")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "findings.csv").write_text("bag,rule\nx,y\n", encoding="utf-8")
    with pytest.raises(ReportError, match=r"bad/findings.csv.*header"):
        load(bad)
    header = ",".join(FINDING_COLUMNS)
    row = "b,r,s,1,x,1,2,c,i,0.5,warning,e,,{},,,,,"
    (bad / "findings.csv").write_text(f"{header}\n{row}\n", encoding="utf-8")
    with pytest.raises(ReportError, match="last_frame"):
        load(bad)
    row = "b,r,s,1,2,1,2,c,i,0.5,fatal,e,,{},,,,,"
    (bad / "findings.csv").write_text(f"{header}\n{row}\n", encoding="utf-8")
    with pytest.raises(ReportError, match="severity"):
        load(bad)


# --- property: arbitrary findings round-trip exactly --------------------------------------

_text = st.text(max_size=40)  # any unicode (no surrogates): commas, quotes, newlines, NUL
_step = st.text(alphabet=string.ascii_letters + string.digits + "_.:-", min_size=1, max_size=12)
_json_leaf = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**62), max_value=2**62)
    | st.floats(allow_nan=False, allow_infinity=False)
    | _text
)
_json = st.recursive(
    _json_leaf,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(_text, inner, max_size=3),
    max_leaves=8,
)
_ints = st.integers(min_value=-(2**62), max_value=2**62)
_optional_float = st.none() | st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def findings(draw: st.DrawFn) -> Finding:
    return Finding(
        bag="bag",
        rule_id=draw(_text),
        source=draw(_text),
        first_frame=draw(_ints),
        last_frame=draw(_ints),
        start_ns=draw(_ints),
        end_ns=draw(_ints),
        claimed=draw(_text),
        inferred=draw(_text),
        confidence=draw(st.floats(allow_nan=False, allow_infinity=False)),
        explanation=draw(_text),
        severity=draw(st.sampled_from(list(Severity))),
        chain=tuple(draw(st.lists(_step, max_size=4))),
        evidence=draw(st.dictionaries(_text, _json, max_size=4)),
        start_s=draw(_optional_float),
        end_s=draw(_optional_float),
        light_id=draw(_text),
        obstacle_x_m=draw(_optional_float),
        obstacle_y_m=draw(_optional_float),
    )


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.lists(findings(), max_size=4))
def test_csv_round_trip_is_exact(tmp_path: Path, items: list[Finding]) -> None:
    write_reports(tmp_path, BagReport("bag", "bag.bag", items), ["csv"])
    back = to_findings(load(tmp_path / "bag"))
    assert back == items
