"""The pyDatalog adapter and `reason`: fresh bases, windows, processes, stats."""

from __future__ import annotations

from importlib import metadata
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_rules_facts import LABELS, Facts, frames, green_scene, merge, red_queue_scene

from datalog import load_pack, reason
from datalog.engine import PINNED_VERSION, run_window
from datalog.reason import split_windows

PROGRAM = "p(F, V) <= a(F, V) & ~b(F)\nb(F) <= c(F, X) & (X > 10)\n"


def test_pinned_engine_version() -> None:
    assert metadata.version("pyDatalog") == PINNED_VERSION


def test_run_window_answers_and_counts() -> None:
    result = run_window(
        PROGRAM, {"a": [(1, 7), (2, 8), (3, 9)], "c": [(2, 11), (3, 5)]}, [("p", 2)]
    )
    assert result.answers["p"] == [(1, 7), (3, 9)]
    assert result.facts == 5 and result.load_s >= 0 and result.query_s >= 0


def test_each_window_starts_from_an_empty_base() -> None:
    run_window(PROGRAM, {"a": [(1, 7)]}, [("p", 2)])
    assert run_window(PROGRAM, {"a": [(2, 8)]}, [("p", 2)]).answers["p"] == [(2, 8)]


def test_query_of_a_predicate_without_facts_is_empty() -> None:
    assert run_window(PROGRAM, {}, [("p", 2)]).answers["p"] == []


def test_strings_and_negative_ints_round_trip() -> None:
    result = run_window("q(F, S) <= a(F, S)\n", {"a": [(-5, "/x/y"), (2**40, "é")]}, [("q", 2)])
    assert result.answers["q"] == [(-5, "/x/y"), (2**40, "é")]


def scene() -> Facts:
    return merge(
        red_queue_scene(0, 600),
        green_scene(650, 1000, claim="red"),
        {"cross_flow": [(f, 4, 3) for f in frames(290, 310)]},
        {"blocker_ahead": [(f, 9, 100) for f in frames(100, 150)]},
    )


def test_windows_give_the_same_result_as_one_base() -> None:
    packs = [load_pack("traffic_light")]
    one = reason(scene(), packs, frames_per_kb=10**6)
    split = reason(scene(), packs, frames_per_kb=300)
    assert one.stats.windows == 1 and split.stats.windows == 4
    assert one.packs == split.packs
    assert len(one.violations()) == 601 - 51 + 351


def test_forked_workers_give_the_same_result() -> None:
    packs = [load_pack("traffic_light"), load_pack("obstacle")]
    facts = scene()
    assert (
        reason(facts, packs, frames_per_kb=300, workers=2).packs
        == reason(facts, packs, frames_per_kb=300).packs
    )


def test_stats_count_facts_and_time_phases() -> None:
    facts = red_queue_scene(0, 99)
    stats = reason(facts, [load_pack("traffic_light")], frames_per_kb=50).stats
    assert stats.windows == 2 and stats.facts == sum(len(r) for r in facts.values())
    assert stats.load_s > 0 and stats.query_s > 0 and stats.wall_s >= stats.load_s
    assert [w.first_frame for w in stats.per_window] == [0, 50]


def test_global_facts_go_to_every_window() -> None:
    facts: Facts = {
        "object_source": [("/o",)],
        "lane_change_cluster": [(5, 1, "x", 3), (15, 1, "x", 3)],
    }
    windows = split_windows(facts, ["object_source", "lane_change_cluster"], 10)
    assert [w[0] for w in windows] == [0, 10]
    assert all(w[1]["object_source"] == [("/o",)] for w in windows)


@settings(max_examples=15, deadline=None)
@given(
    claims=st.lists(
        st.tuples(st.integers(0, 59), st.sampled_from(["red", "green", "yellow"])), max_size=40
    ),
    waiting=st.sets(st.integers(0, 59), max_size=40),
    proceeding=st.sets(st.integers(0, 59), max_size=40),
    size=st.integers(1, 61),
)
def test_window_size_never_changes_the_derivations(
    claims: list[tuple[int, str]], waiting: set[int], proceeding: set[int], size: int
) -> None:
    facts: Facts = {
        "governed": [(f, 1, 100) for f in range(60)],
        "claim_light": [(f, LABELS, s) for f, s in claims],
        "ego_waiting": [(f, 100) for f in waiting],
        "lead_stopped": [(f, 3, 0) for f in waiting],
        "ego_proceeds": [(f, 100, 500) for f in proceeding],
    }
    packs = [load_pack("traffic_light")]
    assert reason(facts, packs, frames_per_kb=size).packs == reason(facts, packs).packs


def _unstaged(program: str, facts: Facts, query: tuple[str, int]) -> list[tuple[object, ...]]:
    """The reference: the whole program and every fact asserted into one pyDatalog base."""
    from pyDatalog import Logic, pyDatalog, pyParser

    Logic()
    try:
        pyParser.load(program, newglobals={})
        for name, rows in facts.items():
            for row in rows:
                pyDatalog.assert_fact(name, *row)
        answer = pyDatalog.ask(f"{query[0]}({', '.join(f'X{i}' for i in range(query[1]))})")
        return sorted(set(answer.answers)) if answer else []
    finally:
        Logic()


@settings(max_examples=20, deadline=None)
@given(
    lead=st.dictionaries(st.integers(0, 29), st.integers(-900, 900), max_size=30),
    waiting=st.sets(st.integers(0, 29), max_size=30),
    proceeding=st.dictionaries(st.integers(0, 29), st.integers(0, 1200), max_size=30),
    claims=st.lists(st.tuples(st.integers(0, 29), st.sampled_from(["red", "green"])), max_size=30),
    moving=st.sets(st.integers(0, 29), max_size=5),
)
def test_staged_evaluation_answers_like_one_unstaged_base(
    lead: dict[int, int],
    waiting: set[int],
    proceeding: dict[int, int],
    claims: list[tuple[int, str]],
    moving: set[int],
) -> None:
    pack = load_pack("traffic_light")
    facts: Facts = {
        "governed": [(f, 1, 100) for f in range(30)],
        "lead_stopped": [(f, 7, d) for f, d in lead.items()],
        "lead_proceeds": [(f, 8, 500) for f in proceeding if f % 3 == 0],
        "ego_waiting": [(f, 100) for f in waiting],
        "ego_proceeds": [(f, 100, s) for f, s in proceeding.items()],
        "claim_light": [(f, LABELS, s) for f, s in claims],
        "cross_moving": [(f, 9, 300) for f in moving],
    }
    queries = [("green_contradicted", 4), ("red_contradicted", 4), ("inferred_light", 2)]
    staged = run_window(pack.program, facts, queries).answers
    for query in queries:
        assert staged[query[0]] == _unstaged(pack.program, facts, query)


def test_facts_of_a_derived_predicate_join_its_rules() -> None:
    facts: Facts = {"a": [(1, 7), (2, 8)], "b": [(1,)], "p": [(5, 5)]}
    assert run_window(PROGRAM, facts, [("p", 2)]).answers["p"] == [(2, 8), (5, 5)]
    assert run_window(PROGRAM, {"a": [(1, 7)]}, [("p", 2)]).answers["p"] == [(1, 7)]


def test_engine_resolvers_are_restored_after_a_window() -> None:
    from pyDatalog import pyEngine

    before = dict(pyEngine.Python_resolvers)
    run_window(PROGRAM, {"a": [(1, 7)], "c": [(1, 20)]}, [("p", 2)])
    assert pyEngine.Python_resolvers == before


def test_windows_in_threads_do_not_share_resolvers() -> None:
    from concurrent.futures import ThreadPoolExecutor

    def window(first: int) -> list[tuple[int | str, ...]]:
        frames = range(first, first + 3000)
        facts: Facts = {"a": [(f, f) for f in frames], "c": [(f, 20) for f in frames[::2]]}
        return run_window(PROGRAM, facts, [("p", 2)]).answers["p"]

    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(window, [0, 10_000, 20_000, 30_000]))
    for first, rows in zip([0, 10_000, 20_000, 30_000], results, strict=True):
        assert rows == [(f, f) for f in range(first + 1, first + 3000, 2)]


def test_rules_reach_pyDatalog_as_clauses_never_as_text(monkeypatch: pytest.MonkeyPatch) -> None:
    """pyDatalog's text loaders, and compiling or running any Python, fail the test: a pack
    still loads and runs, with the same answers as before (the scene's expected violations)."""
    import ast
    import builtins

    from pyDatalog import pyDatalog, pyParser

    from datalog import engine

    def refuse(*_args: object, **_kwargs: object) -> None:
        raise AssertionError("a text loader or compiler of Python was called")

    real_compile = builtins.compile

    def parse_only(source: Any, filename: Any, mode: str, flags: int = 0, *a: Any, **k: Any) -> Any:
        if not flags & ast.PyCF_ONLY_AST:  # ast.parse (the linter) stops at a syntax tree
            refuse()
        return real_compile(source, filename, mode, flags, *a, **k)

    for module, name in [
        (pyParser, "load"),
        (pyParser, "add_program"),
        (pyParser, "ask"),
        (pyDatalog, "load"),
        (pyDatalog, "ask"),
        (builtins, "exec"),
        (builtins, "eval"),
    ]:
        monkeypatch.setattr(module, name, refuse)
    monkeypatch.setattr(builtins, "compile", parse_only)
    engine._plan.cache_clear()  # build this process's rule bases afresh, under the patches
    engine._rules_base.cache_clear()
    packs = [load_pack("traffic_light")]
    result = reason(scene(), packs, frames_per_kb=300)
    assert len(result.violations()) == 601 - 51 + 351
    derived = run_window(PROGRAM, {"a": [(1, 7), (2, 8)], "b": [(1,)]}, [("p", 2)])
    assert derived.answers["p"] == [(2, 8)]  # facts of a derived predicate: a fresh base
    reflected = run_window("q(F) <= a(F, X) & (3 < X)\n", {"a": [(1, 3), (2, 4)]}, [("q", 1)])
    assert reflected.answers["q"] == [(2,)]  # a constant on the left: as Python evaluated it


@pytest.mark.parametrize("op", ["<", "<=", ">", ">=", "==", "!="])
def test_built_clauses_answer_like_pyDatalogs_text_loader(op: str) -> None:
    program = (
        f"p(F, X) <= a(F, X, S) & (X {op} 5) & ~b(F, 'z')\n"
        f"q(F, X) <= a(F, X, S) & (5 {op} X) & (S {op} 'm')\n"
        f"r(F, S) <= a(F, X, S) & a(F, Y, T) & (X {op} Y) & ('m' {op} T) & b(F, -1)\n"
    )
    facts: Facts = {
        "a": [(f, x, s) for f in range(3) for x in (-1, 4, 5, 6) for s in ("a", "m", "z")],
        "b": [(0, "z"), (1, -1), (2, -1), (2, "y")],
    }
    for query in [("p", 2), ("q", 2), ("r", 2)]:
        mine = run_window(program, facts, [query]).answers[query[0]]
        assert mine == _unstaged(program, facts, query)
