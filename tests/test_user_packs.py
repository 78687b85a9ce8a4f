"""Packs of a user's (issue 15, item 6): what the loader refuses instead of letting a finding
read "?", parameters by the pack's name, and scoring only the packs that ran."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest
from test_eval_incidents import OBJ, TL, _f, _manifest, _row

from audit.cli import main
from audit.scoring.incidents import score_findings
from datalog import RuleError, load_pack
from datalog.evidence import (
    EVIDENCE_FIELDS,
    obstacle_evidence,
    traffic_light_evidence,
)
from datalog.pack import SubRule

ROOT = Path(__file__).resolve().parents[1]
PACK_DL = """drives(F, 'drives_through', L) <= ego_proceeds(F, E, S) & (S >= {min_speed_cmps})
    & governed(F, L, G)
red_while_driving(F, S, Sub, W) <= claim_light(F, S, 'red') & drives(F, Sub, W)
"""
PACK_TOML = """[pack]
description = "red claimed while the ego drives through"
evidence = "traffic_light"
requires = ["claim_light", "governed", "ego_proceeds"]
text_fields = ["ego_speed_mps", "light_ids"]

[params.min_speed_cmps]
default = 500
unit = "cm/s"
description = "slowest speed that counts"

[[subrules]]
id = "drives_through"
head = "drives"
witness = "light"
clause = "the ego drove through at {ego_speed_mps} m/s"

[[rules]]
id = "my_lights.red_while_driving"
head = "red_while_driving"
claimed = "red"
inferred = "green"
explanation = "Claimed {claimed} for light {light_ids}, but {reasons}."
"""


def write_pack(folder: Path, toml: str = PACK_TOML, dl: str = PACK_DL) -> Path:
    (folder / "my_lights.toml").write_text(toml, encoding="utf-8")
    (folder / "my_lights.dl").write_text(dl, encoding="utf-8")
    return folder / "my_lights.dl"


def test_the_pack_as_written_loads(tmp_path: Path) -> None:
    assert [r.id for r in load_pack(write_pack(tmp_path)).rule_specs] == [
        "my_lights.red_while_driving"
    ]


def test_a_rule_explanation_field_must_be_filled_for_every_sub_rule(tmp_path: Path) -> None:
    """{ego_speed_mps} in the rule's sentence, and a second sub-rule, red_*, for which the
    traffic_light evidence never fills it: refused, naming the explanation and the sub-rule."""
    toml = PACK_TOML.replace(
        '"Claimed {claimed} for light {light_ids}, but {reasons}."',
        '"Claimed {claimed} at {ego_speed_mps} m/s, but {reasons}."',
    )
    toml += '\n[[subrules]]\nid = "red_also"\nhead = "drives"\nwitness = "light"\n'
    dl = PACK_DL + "drives(F, 'red_also', L) <= ego_proceeds(F, E, S) & governed(F, L, G)\n"
    with pytest.raises(RuleError) as err:
        load_pack(write_pack(tmp_path, toml, dl))
    message = str(err.value)
    assert "\n" not in message
    assert "[[rules]] my_lights.red_while_driving explanation" in message
    assert "field {ego_speed_mps} is not filled for sub-rule 'red_also'" in message


def test_a_field_read_from_a_signal_the_sub_rule_never_uses_is_refused(tmp_path: Path) -> None:
    """A sub-rule of waiting not named red_*: traffic_light reads its ego_dist_m from
    ego_proceeds, which its rule never uses (the explanation would read "stood ? m")."""
    dl = PACK_DL.replace(
        "ego_proceeds(F, E, S) & (S >= {min_speed_cmps})", "ego_waiting(F, E) & (E >= 0)"
    )
    toml = PACK_TOML.replace('"ego_proceeds"]', '"ego_proceeds", "ego_waiting"]')
    toml = toml.replace('["ego_speed_mps", "light_ids"]', '["ego_dist_m", "light_ids"]')
    toml = toml.replace("drove through at {ego_speed_mps} m/s", "stood {ego_dist_m} m before")
    toml = toml.replace("[params.min_speed_cmps]", "[params.unused_cm]")
    with pytest.raises(
        RuleError,
        match=r"field \{ego_dist_m\} is not filled for sub-rule "
        r"'drives_through'.*do not use ego_proceeds$",
    ):
        load_pack(write_pack(tmp_path, toml, dl))
    red = write_pack(
        tmp_path,
        toml.replace('"drives_through"', '"red_waits"'),
        dl.replace("'drives_through'", "'red_waits'"),
    )
    assert load_pack(red).subrule("red_waits") is not None  # read from ego_waiting: it loads


def test_a_witness_outside_the_vocabulary_is_refused(tmp_path: Path) -> None:
    toml = PACK_TOML.replace('witness = "light"', 'witness = "lights"')
    with pytest.raises(RuleError, match=r"drives_through: witness = 'lights'; one of vehicle"):
        load_pack(write_pack(tmp_path, toml))


def test_an_unknown_key_of_an_exception_is_refused(tmp_path: Path) -> None:
    toml = PACK_TOML + '\n[[exceptions]]\nid = "ab_x"\ndescripton = "typo"\n'
    with pytest.raises(RuleError, match=r"\[\[exceptions\]\]: unknown key 'descripton'"):
        load_pack(write_pack(tmp_path, toml))


SUB_IDS = ("red_queue", "red_first_in_line", "red_cross_flow", "green_with_lead", "green_free")


@pytest.mark.parametrize("sub_id", [*SUB_IDS, "waits_first", "drives_through", "redish"])
def test_the_fields_table_says_what_traffic_light_evidence_fills(sub_id: str) -> None:
    """EVIDENCE_FIELDS, which the loader checks templates with, against the function itself:
    with every signal it reads present for the witness, a field reads "?" exactly where the
    table reads it from nothing, and with only the signal the table names it is filled."""
    w, f = 7, 3
    index = {
        "governed": {f: [(f, 5, 300)]},
        "ego_waiting": {f: [(f, 300)]},
        "ego_proceeds": {f: [(f, 300, 800)]},
        "lead_stopped": {f: [(f, w, 50)]},
        "lead_proceeds": {f: [(f, w, 900)]},
        "cross_flow": {f: [(f, w, 4)]},
    }
    text = traffic_light_evidence([(f, sub_id, w)], index).text
    sub = SubRule(sub_id, "h", "vehicle", "", "")
    table = EVIDENCE_FIELDS["traffic_light"]
    assert set(table) == set(text)
    reads = {k: rule.reads(sub) for k, rule in table.items()}
    assert {k for k, v in text.items() if v != "?"} == {k for k, v in reads.items() if v}
    for name, signal in reads.items():
        if signal is not None:
            alone = traffic_light_evidence([(f, sub_id, w)], {signal: index[signal]}).text
            assert alone[name] != "?", (name, signal)


@pytest.mark.parametrize(("witness", "filled"), [("cluster", True), ("vehicle", False)])
def test_the_fields_table_says_what_obstacle_evidence_fills(witness: str, filled: bool) -> None:
    f, cluster = 3, 7
    index = {
        "lane_change_cluster": {f: [(f, cluster, "change_lane_left", 3)]},
        "cluster_junction_dist": {cluster: [(cluster, 8000)]},
        "swerve_obstacle_at": {cluster: [(cluster, 100, 200)]},
    }
    w = cluster if witness == "cluster" else 12  # a vehicle id is no cluster
    text = obstacle_evidence([(f, "s", w)], index).text
    table = EVIDENCE_FIELDS["obstacle"]
    assert set(table) == set(text)
    unfilled = {"?", "more than the limit"}
    # without a cluster witness only cluster_ids has a value: the witness, a vehicle id then,
    # called a cluster (the table refuses it too)
    expected = set(table) if filled else {"cluster_ids"}
    assert {k for k, v in text.items() if v not in unfilled} == expected
    sub = SubRule("s", "h", witness, "", "")
    assert all((rule.reads(sub) is not None) == filled for rule in table.values())


def test_a_config_sets_a_user_packs_parameters_by_its_name(tmp_path: Path) -> None:
    dl = write_pack(tmp_path)
    bag = tmp_path / "town_grid_100.bag"
    shutil.copy(ROOT / "sample_bags" / bag.name, bag)
    args = [str(bag), "--rules", str(dl), "--quiet"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 1  # the ego drives at 13 m/s
    config = tmp_path / "audit.toml"
    config.write_text("[rules.my_lights]\nmin_speed_cmps = 1400\n", encoding="utf-8")
    assert main([*args, "--out", str(tmp_path / "b"), "--config", str(config)]) == 0


def test_only_the_packs_that_ran_are_scored_each_against_its_error_kinds() -> None:
    manifest = _manifest(
        [("traffic_light_flip", TL, 100, 120, True), ("obstacle_missing", OBJ, 10, 20, True)]
    )
    findings = [_f("my_lights.r", TL, 105, 110), _f("traffic_light.r", TL, 300, 301)]
    table = score_findings(findings, manifest, pack_kinds={"my_lights": ["traffic_light_flip"]})
    assert set(table["pack"]) == {"my_lights"}  # neither obstacle (not run) nor traffic_light
    mine = _row(table, "my_lights", "(all)")
    assert (mine["errors"], mine["tp"], mine["fp"], mine["fn"]) == (1, 1, 0, 0)
    both = score_findings(
        findings,
        manifest,
        pack_kinds={"my_lights": ["traffic_light_flip"], "traffic_light": ["traffic_light_flip"]},
    )
    builtin = _row(both, "traffic_light", "(all)")
    assert (builtin["errors"], builtin["tp"], builtin["fp"], builtin["fn"]) == (1, 0, 1, 1)
    assert isinstance(both, pd.DataFrame) and "obstacle" not in set(both["pack"])
