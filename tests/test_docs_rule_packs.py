"""docs/rule-packs.md is enough to write a pack: its worked example, taken from the page as
written, lists, explains, runs and evaluates; the error it shows is the loader's; and every
key, field and witness the loader accepts is on the page."""

from __future__ import annotations

import csv
import re
import shlex
import shutil
from pathlib import Path

import pytest

from audit.cli import main
from datalog import registry
from datalog.evidence import EVIDENCE_FIELDS
from datalog.pack import GENERIC_FIELDS

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "rule-packs.md").read_text(encoding="utf-8")
EXAMPLE = DOC[DOC.index("## A worked example") :]


def _files() -> dict[str, str]:
    """The example's files: fenced blocks whose info string names a file (```toml x.toml)."""
    blocks = re.findall(r"```\w+ (\S+\.(?:dl|toml))\n(.*?)\n```", EXAMPLE, flags=re.S)
    return {name: text + "\n" for name, text in blocks}


def _commands() -> list[list[str]]:
    (block,) = re.findall(r"```sh\n(.*?)\n```", EXAMPLE, flags=re.S)
    return [shlex.split(line) for line in block.splitlines() if line.strip()]


@pytest.fixture()
def workdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A folder as the page assumes it: packs/ with the example, sample_bags/ with the log."""
    files = _files()
    assert sorted(files) == ["my_lights.dl", "my_lights.toml"]
    (tmp_path / "packs").mkdir()
    for name, text in files.items():
        (tmp_path / "packs" / name).write_text(text, encoding="utf-8")
    (tmp_path / "sample_bags").mkdir()
    for name in ("town_grid_100.bag", "town_grid_100.manifest.csv"):
        shutil.copy(ROOT / "sample_bags" / name, tmp_path / "sample_bags")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_worked_example_lists_explains_runs_and_evaluates(
    workdir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    listing, explaining, running, evaluating = _commands()
    assert listing[:2] == ["audit", "list-rules"] and main(listing[1:]) == 0
    out = capsys.readouterr().out
    assert "my_lights: A red claim" in out and "my_lights.red_while_driving" in out

    assert explaining[:2] == ["audit", "explain"] and main(explaining[1:]) == 0
    out = capsys.readouterr().out
    assert out.startswith("my_lights.red_while_driving\n")
    assert "my_lights.drives_through: the ego drives through" in out
    assert "min_speed_cmps = 500 cm/s" in out

    assert "--rules" in running and main([*running[1:], "--out", "out", "--quiet"]) == 1
    capsys.readouterr()
    with open(workdir / "out" / "town_grid_100.bag" / "findings.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["rule_id"], r["first_frame"], r["last_frame"]) for r in rows] == [
        ("my_lights.red_while_driving", "92", "111"),
        ("my_lights.red_while_driving", "246", "255"),
    ]
    quoted = re.search(r'explained as "(.*?)";', " ".join(EXAMPLE.split())).group(1)
    assert rows[0]["explanation"] == quoted and rows[0]["light_id"] == "8"

    assert evaluating[:2] == ["audit", "eval"]
    assert main([*evaluating[1:], "--out", "eval", "--quiet"]) == 0
    shown = [line.split() for line in capsys.readouterr().out.splitlines()]
    assert {row[1] for row in shown[1:]} == {"my_lights"}  # the table printed
    with open(workdir / "eval" / "eval.csv", encoding="utf-8") as fh:
        scores = list(csv.DictReader(fh))
    assert {r["pack"] for r in scores} == {"my_lights"}  # its name, not its path; no other pack
    (total,) = [r for r in scores if r["bag"] == "(total)"]
    assert (total["errors"], total["tp"], total["fp"]) == ("2", "2", "0")


def _variant(workdir: Path, sub_id: str) -> None:
    """The page's variant of the example: a sub-rule of waiting, rule and clause as quoted."""
    (rule,) = re.findall(r"`(held\(F, 'waits_first', L\) <= .*?)`", EXAMPLE)
    (clause,) = re.findall(r'the clause\s+"(.*?)"', EXAMPLE)
    dl, toml = workdir / "packs" / "my_lights.dl", workdir / "packs" / "my_lights.toml"
    dl.write_text(
        rule.replace("waits_first", sub_id)
        + "\nred_while_driving(F, S, Sub, W) <= claim_light(F, S, 'red') & held(F, Sub, W)\n"
    )
    text = _files()["my_lights.toml"].replace('id = "drives_through"', f'id = "{sub_id}"')
    text = text.replace('head = "drives"', 'head = "held"')
    text = text.replace('"ego_proceeds"]', '"ego_proceeds", "ego_waiting"]')
    text = text.replace('["ego_speed_mps", "light_ids"]', '["ego_dist_m", "light_ids"]')
    text = re.sub(r'clause = ".*"', f'clause = "{clause}"', text)
    toml.write_text(text)


def test_the_error_the_page_shows_is_the_loaders(
    workdir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (shown,) = re.findall(r"```text\n(audit: error: .*?)\n```", DOC, flags=re.S)
    _variant(workdir, "waits_first")
    assert main(["list-rules", "--pack", "packs/my_lights.dl"]) == 2
    assert capsys.readouterr().err.strip() == shown
    _variant(workdir, "red_waits_first")  # as the page says, the red_ name makes it load
    assert main(["list-rules", "--pack", "packs/my_lights.dl"]) == 0


def test_every_key_field_and_witness_the_loader_accepts_is_documented() -> None:
    keys = (
        registry.TOP_KEYS
        | registry.PACK_KEYS
        | registry.PARAM_KEYS
        | registry.SUBRULE_KEYS
        | registry.EXCEPTION_KEYS
        | registry.RULE_KEYS
    )
    names = keys | GENERIC_FIELDS | set(registry.WITNESSES) | set(EVIDENCE_FIELDS)
    names |= {f for fields in EVIDENCE_FIELDS.values() for f in fields}
    forms = ("`{}`", "`[{}]`", "`[[{}]]`", "`[{}.")  # a key, a table, an array, [params.X]
    missing = sorted(n for n in names if not any(f.format(n) in DOC for f in forms))
    assert not missing, f"docs/rule-packs.md does not mention {missing}"
