"""Regressions for defects found in review: each failed with a raw Python error before."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_datalog_lint import GOOD, write_pack

from audit.sim import SimConfig
from datalog import load_pack
from datalog.errors import RuleError
from datalog.findings import FINDING_COLUMNS
from reports import load
from reports.errors import ReportError


def test_dotted_output_names_keep_their_name(tmp_path: Path) -> None:
    cfg = SimConfig(out=tmp_path / "town.v2.bag", container="both")
    assert [p.name for p in cfg.out_paths()] == ["town.v2.bag", "town.v2.mcap"]


@pytest.mark.parametrize(
    "rules",
    [GOOD + "# a lone } in a comment\n", GOOD.replace("{gap_cm}", "{gap_cm:zz}")],
)
def test_stray_braces_in_a_user_pack_are_rule_errors(tmp_path: Path, rules: str) -> None:
    with pytest.raises(RuleError, match="user"):
        load_pack(write_pack(tmp_path, rules))


def test_params_entry_that_is_not_a_table_is_a_rule_error(tmp_path: Path) -> None:
    path = write_pack(tmp_path, GOOD)
    toml = path.with_suffix(".toml")
    toml.write_text(
        toml.read_text().replace("[params.gap_cm]", "[params]\nfoo = 3\n[params.gap_cm]")
    )
    with pytest.raises(RuleError, match="foo"):
        load_pack(path)


def test_an_integer_beyond_int64_in_findings_csv_is_a_report_error(tmp_path: Path) -> None:
    header = ",".join(FINDING_COLUMNS)
    row = f"b,r,s,{2**70},{2**70 + 1},1,2,c,i,0.5,warning,e,,{{}},,,,,"
    (tmp_path / "findings.csv").write_text(f"{header}\n{row}\n", encoding="utf-8")
    with pytest.raises(ReportError, match=r"findings\.csv: column 'first_frame'"):
        load(tmp_path)


def test_a_user_copy_of_a_builtin_pack_borrows_its_evidence(tmp_path: Path) -> None:
    from datalog.registry import PACK_DIR

    dl = tmp_path / "my_lights.dl"
    dl.write_text((PACK_DIR / "traffic_light.dl").read_text())
    toml = (PACK_DIR / "traffic_light.toml").read_text()
    toml = toml.replace('name = "traffic_light"', 'name = "my_lights"')
    toml = toml.replace('id = "traffic_light.', 'id = "my_lights.')
    (tmp_path / "my_lights.toml").write_text(toml)
    with pytest.raises(RuleError, match=r"evidence = NAME"):
        load_pack(dl)  # its text fields would stay unfilled
    borrowed = toml.replace('name = "my_lights"', 'name = "my_lights"\nevidence = "traffic_light"')
    (tmp_path / "my_lights.toml").write_text(borrowed)
    assert load_pack(dl).evidence is load_pack("traffic_light").evidence
