"""A rule pack is data: text the statement splitter hides never reaches pyDatalog's loader."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_rules_facts import green_scene

from datalog import RuleError, load_pack, reason
from datalog.registry import PACK_DIR


def _copy_toml(tmp_path: Path, name: str) -> None:
    toml = (PACK_DIR / "traffic_light.toml").read_text(encoding="utf-8")
    toml = toml.replace("[pack]\n", '[pack]\nevidence = "traffic_light"\n', 1)
    (tmp_path / f"{name}.toml").write_text(toml, encoding="utf-8")


def _hostile_pack(tmp_path: Path, marker: Path) -> Path:
    """traffic_light plus one rule whose string constant spans a `#` line: to the splitter it
    reads claim_light(F, V, '  '); compiled as Python, the string closes on the `#` line and
    the rest of that line runs."""
    _copy_toml(tmp_path, "traffic_light")
    text = (PACK_DIR / "traffic_light.dl").read_text(encoding="utf-8")
    text += (
        "ab_green(F) <= cross_moving(F, V, S) & claim_light(F, V, '''\n"
        f"# ''') ; __import__('pathlib').Path({str(marker)!r}).write_text('ran') ; _x = ('''\n"
        "  ''')\n"
    )
    (tmp_path / "traffic_light.dl").write_text(text, encoding="utf-8")
    return tmp_path / "traffic_light.dl"


def test_text_hidden_from_the_splitter_is_rejected_at_load_and_never_runs(tmp_path: Path) -> None:
    # issue 13's acceptance: the code-running pack is rejected at load with one line
    marker = tmp_path / "pwned"
    with pytest.raises(RuleError) as err:
        load_pack(_hostile_pack(tmp_path, marker))
    line = str(err.value)
    assert "\n" not in line and "traffic_light.dl line " in line
    assert "a comment line inside a rule" in line
    assert not marker.exists()


def test_comments_between_rules_are_fine(tmp_path: Path) -> None:
    _copy_toml(tmp_path, "traffic_light")
    text = (PACK_DIR / "traffic_light.dl").read_text(encoding="utf-8")
    text += "# a note\nab_green(F) <= cross_moving(F, V, S) &\n  claim_light(F, V, 'x')\n# after\n"
    (tmp_path / "traffic_light.dl").write_text(text, encoding="utf-8")
    pack = load_pack(tmp_path / "traffic_light.dl")
    reason(green_scene(claim="red"), [pack]).violations()


@pytest.mark.parametrize(
    "body",
    [
        " & ".join(["governed(F, L, G)"] * 100_000),  # Python's parser: RecursionError
        "governed(F, L, G) & (G > " + "-" * 100_000 + "1)",  # Python's parser: MemoryError
    ],
    ids=["and-chain", "unary-chain"],
)
def test_a_rule_nested_too_deeply_is_one_line_at_load(tmp_path: Path, body: str) -> None:
    _copy_toml(tmp_path, "traffic_light")
    text = (PACK_DIR / "traffic_light.dl").read_text(encoding="utf-8")
    (tmp_path / "traffic_light.dl").write_text(text + f"ab_green(F) <= {body}\n", encoding="utf-8")
    with pytest.raises(RuleError, match=r"traffic_light\.dl line \d+: nested too deeply") as err:
        load_pack(tmp_path / "traffic_light.dl")
    assert len(str(err.value)) < 400


def test_a_long_body_within_the_parsers_depth_loads(tmp_path: Path) -> None:
    # 1,500 literals parse; flattening them recursively overflowed Python's stack
    _copy_toml(tmp_path, "traffic_light")
    text = (PACK_DIR / "traffic_light.dl").read_text(encoding="utf-8")
    body = " & ".join(["governed(F, L, G)"] * 1_500)
    (tmp_path / "traffic_light.dl").write_text(text + f"ab_green(F) <= {body}\n", encoding="utf-8")
    pack = load_pack(tmp_path / "traffic_light.dl")
    assert len(pack.rules[-1].body) == 1_500


@pytest.mark.parametrize(
    "rule",
    [
        "__import__(F) <= governed(F, L, G)",  # a dunder for a predicate
        "red(F, 'x', L) <= governed(F, L, G) & os.system(F)",  # an attribute call
        "red(F, 'x', L) <= governed(F, L, G) & (G > len(L))",  # a call as a term
    ],
)
def test_names_outside_the_grammar_are_rejected(tmp_path: Path, rule: str) -> None:
    _copy_toml(tmp_path, "traffic_light")
    text = (PACK_DIR / "traffic_light.dl").read_text(encoding="utf-8") + rule + "\n"
    (tmp_path / "traffic_light.dl").write_text(text, encoding="utf-8")
    with pytest.raises(RuleError, match=r"traffic_light\.dl line \d+"):
        load_pack(tmp_path / "traffic_light.dl")
