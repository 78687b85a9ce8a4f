"""The linter turns each pyDatalog trap into a RuleError naming the pack, line and problem."""

from __future__ import annotations

from pathlib import Path

import pytest

from datalog import RuleError, load_pack, register_pack_folder
from datalog.registry import list_packs

TOML = """
[pack]
name = "user"
description = "a test pack"
requires = {requires}

[params.gap_cm]
default = 300
unit = "cm"
description = "a gap"

[[rules]]
id = "user.bad_claim"
head = "bad"
severity = "warning"
claimed = "green"
inferred = "red"
explanation = "Claimed {{claimed}} from {{first_frame}}."
"""

GOOD = (
    "bad(F, S, 'sub', V) <= claim_light(F, S, 'green') & lead_stopped(F, V, D) & (D < {gap_cm})\n"
)


def write_pack(
    tmp_path: Path, rules: str, requires: str = '["claim_light", "lead_stopped"]', toml: str = TOML
) -> Path:
    (tmp_path / "user.dl").write_text(rules, encoding="utf-8")
    (tmp_path / "user.toml").write_text(toml.format(requires=requires), encoding="utf-8")
    return tmp_path / "user.dl"


def lint_error(tmp_path: Path, rules: str, **kw: str) -> str:
    with pytest.raises(RuleError) as info:
        load_pack(write_pack(tmp_path, rules, **kw))
    return str(info.value)


def test_a_good_user_pack_loads_from_a_path(tmp_path: Path) -> None:
    pack = load_pack(write_pack(tmp_path, GOOD))
    assert pack.name == "user" and pack.params == {"gap_cm": 300}
    assert "(D < 300)" in pack.program


def test_negation_before_its_variable_is_bound(tmp_path: Path) -> None:
    rules = GOOD + "ab(F, V) <= claim_light(F, S, 'red') & ~lead_stopped(F, V, D)\n"
    msg = lint_error(tmp_path, rules)
    assert "pack user, user.dl line 2" in msg and "variable V in negated literal" in msg


def test_comparison_before_its_variable_is_bound(tmp_path: Path) -> None:
    rules = "bad(F, S, 'x', V) <= claim_light(F, S, 'green') & (D < 3) & lead_stopped(F, V, D)\n"
    assert "variable D in comparison" in lint_error(tmp_path, rules)


def test_underscore_is_rejected(tmp_path: Path) -> None:
    rules = "bad(F, S, 'x', V) <= claim_light(F, S, _) & lead_stopped(F, V, _)\n"
    assert "`_`" in lint_error(tmp_path, rules)


def test_cycle_through_negation_is_rejected(tmp_path: Path) -> None:
    rules = GOOD + (
        "p(F) <= claim_light(F, S, 'red') & ~q(F)\nq(F) <= claim_light(F, S, 'red') & ~p(F)\n"
    )
    msg = lint_error(tmp_path, rules)
    assert "not stratified" in msg and "line 2" in msg


def test_positive_recursion_is_allowed(tmp_path: Path) -> None:
    rules = GOOD + ("p(F) <= claim_light(F, S, 'red')\np(F) <= p(F) & claim_light(F, S, 'green')\n")
    assert load_pack(write_pack(tmp_path, rules)).arities["p"] == 1


def test_head_may_not_redefine_a_signal(tmp_path: Path) -> None:
    rules = GOOD + "lead_stopped(F, V, D) <= lead_stopped(F, V, D)\n"
    assert "redefines a signal" in lint_error(tmp_path, rules)


def test_undeclared_signal_is_rejected(tmp_path: Path) -> None:
    rules = GOOD + "p(F) <= claim_light(F, S, 'red') & ego_waiting(F, D)\n"
    assert "ego_waiting is used but not declared" in lint_error(tmp_path, rules)


def test_unknown_predicate_is_rejected(tmp_path: Path) -> None:
    rules = GOOD + "p(F) <= claim_light(F, S, 'red') & ~mystery(F)\n"
    assert "mystery is neither a declared signal nor derived" in lint_error(tmp_path, rules)


def test_required_predicate_must_be_a_signal(tmp_path: Path) -> None:
    msg = lint_error(tmp_path, GOOD, requires='["claim_light", "lead_stopped", "teleport"]')
    assert "'teleport' is not a signal" in msg


def test_wrong_arity_is_rejected(tmp_path: Path) -> None:
    rules = GOOD + "p(F) <= claim_light(F, S)\n"
    assert "claim_light takes 3 arguments" in lint_error(tmp_path, rules)


def test_rules_must_be_frame_local(tmp_path: Path) -> None:
    rules = GOOD + "p(F) <= claim_light(F, S, 'red') & claim_light(G, S, 'green')\n"
    assert "frame variable" in lint_error(tmp_path, rules)


def test_unbound_head_variable_is_rejected(tmp_path: Path) -> None:
    rules = GOOD + "p(F, X) <= claim_light(F, S, 'red')\n"
    assert "head variable X" in lint_error(tmp_path, rules)


def test_declared_rule_head_must_exist(tmp_path: Path) -> None:
    assert "rule user.bad_claim head 'bad' is not derived" in lint_error(
        tmp_path, "other(F) <= claim_light(F, S, 'red')\n"
    )


def test_unknown_placeholder_and_parameters(tmp_path: Path) -> None:
    rules = GOOD.replace("{gap_cm}", "{gap_m}")
    assert "placeholder {gap_m}" in lint_error(tmp_path, rules)
    path = write_pack(tmp_path, GOOD)
    with pytest.raises(RuleError, match="unknown parameter 'gap_m'"):
        load_pack(path, {"gap_m": 3})
    with pytest.raises(RuleError, match="must be an integer"):
        load_pack(path, {"gap_cm": 2.5})


def test_unknown_toml_key_and_template_field(tmp_path: Path) -> None:
    extra = TOML.replace('description = "a test pack"', 'descripton = "typo"')
    assert "unknown key 'descripton'" in lint_error(tmp_path, GOOD, toml=extra)
    bad = TOML.replace("{{first_frame}}", "{{speed}}")
    assert "template field {speed}" in lint_error(tmp_path, GOOD, toml=bad)


def test_unknown_pack_names_the_known_ones() -> None:
    with pytest.raises(RuleError, match=r"unknown rule pack 'trafic_light'.*traffic_light"):
        load_pack("trafic_light")


def test_registry_rejects_duplicates(tmp_path: Path) -> None:
    folder = tmp_path / "packs"
    folder.mkdir()
    write_pack(folder, GOOD)
    (folder / "user.dl").rename(folder / "traffic_light.dl")
    with pytest.raises(RuleError, match="already registered"):
        register_pack_folder(folder)
    assert "traffic_light" in list_packs()


def test_strata_put_every_predicate_above_what_it_reads() -> None:
    from datalog.lint import parse_program, strata

    text = (
        "top(F) <= mid(F) & ~low(F)\n"
        "mid(F) <= a(F)\n"
        "low(F) <= b(F)\n"
        "reach(X, Y) <= edge(X, Y)\n"
        "reach(X, Y) <= edge(X, Z) & reach(Z, Y)\n"
        "far(X) <= reach(X, Y) & ~near(X)\n"
        "near(X) <= edge(X, Y) & hop(Y)\n"
        "hop(Y) <= mid(Y)\n"
    )
    stages = strata(parse_program("p", "p.dl", text))
    level = {pred: i for i, stage in enumerate(stages) for pred in stage}
    assert set(level) == {"top", "mid", "low", "reach", "far", "near", "hop"}
    assert level["mid"] == level["low"] == level["reach"] == 0
    assert level["top"] > level["mid"] and level["hop"] > level["mid"]
    assert level["near"] > level["hop"] and level["far"] > max(level["near"], level["reach"])


def test_strata_keep_a_recursive_component_in_one_stage() -> None:
    from datalog.lint import parse_program, strata

    text = "p(X) <= a(X)\np(X) <= q(X)\nq(X) <= p(X) & b(X)\nr(X) <= q(X) & ~a(X)\n"
    stages = strata(parse_program("p", "p.dl", text))
    assert stages == [("p", "q"), ("r",)]


def test_comparison_of_two_constants_is_rejected(tmp_path: Path) -> None:
    rules = GOOD.replace("(D < {gap_cm})", "(D < {gap_cm}) & (1 < 2)")
    msg = lint_error(tmp_path, rules)
    assert "pack user, user.dl line 1" in msg and "compares two constants" in msg
