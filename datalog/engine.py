"""The one pyDatalog adapter: rules in, facts in, answers out, one stratum at a time.

pyDatalog keeps its knowledge base in per-thread global state (`Logic.tl.logic`); every call
here installs a fresh base for this thread (a copy of the parsed rules, no facts) and drops
it afterwards, so nothing escapes: callers pass plain tuples and get plain tuples back.

What makes it fast (bench/bench_reasoning.py, 6,000 frames, 1 process, same run: 4.3 s
before these changes, 1.1 s after):

- **Staged by strata.** pyDatalog is top-down (SLG resolution): a negation or a literal with
  bound arguments opens one table per binding and re-derives everything beneath it for that
  frame, and each query starts from empty tables. So the derived predicates are answered
  stratum by stratum (`lint.strata`), each asked once with all arguments free, and every
  answered stratum is then served to the strata above as plain facts. Same answers
  (stratified negation; the rules themselves stay loaded, so order only affects speed).
- **Facts served by resolvers.** Signal facts and answered strata are not asserted into the
  engine (about 10 µs a fact): they sit in `_Table`s that pyDatalog calls through its
  `Python_resolvers` hook for each lookup of that predicate. The tables only look rows up
  by bound argument; all reasoning stays in the rules.
- **Rules built once per process**, not once per window (`_rules_base`).

Rules never reach pyDatalog as text: its loader (`pyParser.load`) compiles and runs its input
as Python. The engine's clauses are built from datalog.lint's parse of the program through
pyEngine (`Var`, `Term_of`, `Literal`, `Clause`, `assert_`), as that loader would have built
them (tests/test_datalog_engine.py checks both give the same answers).
- The cyclic garbage collector is off around load and query (2.5 to 3x on this workload).

`Python_resolvers` is one module-level dict of the engine: it is filled per window and
restored afterwards. The hook, `Logic(base)` copies and `Pred_registry` are engine
internals, hence the pinned version, `check_engine()` and tests/test_datalog_engine.py.
"""

from __future__ import annotations

import gc
import threading
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from importlib import metadata
from typing import Any

from pyDatalog import Logic, pyEngine

from datalog.errors import RuleError
from datalog.lint import Atom, Comparison, ParsedRule, Term, Var, parse_program, strata

PINNED_VERSION = "0.22.4"

Row = tuple[int | str, ...]

# `pyEngine.Python_resolvers` is shared by every thread (the rest of pyDatalog's state is
# per thread): windows run one at a time per process. Threads never sped pyDatalog up anyway
# (the GIL); parallel windows run in forked processes (datalog.reason).
_ENGINE_LOCK = threading.Lock()


@dataclass(frozen=True)
class WindowResult:
    """Answers of one knowledge base: query predicate -> rows, and what it cost."""

    answers: dict[str, list[Row]]
    load_s: float
    query_s: float
    facts: int


@dataclass(frozen=True)
class _Plan:
    """What the rule text says about evaluation order, computed once per program."""

    rules: tuple[ParsedRule, ...]  # the program as parsed by datalog.lint
    stages: tuple[tuple[str, ...], ...]  # derived predicates, lower strata first
    arities: Mapping[str, int]  # every predicate the rules name -> arity
    reads: Mapping[str, frozenset[str]]  # derived predicate -> predicates its bodies read

    def derived(self, pred: str) -> bool:
        return pred in self.reads

    def needed(self, wanted: Iterable[str]) -> set[str]:
        """The derived predicates `wanted` depends on, themselves included."""
        todo = [p for p in wanted if self.derived(p)]
        seen: set[str] = set()
        while todo:
            pred = todo.pop()
            if pred not in seen:
                seen.add(pred)
                todo.extend(p for p in self.reads[pred] if self.derived(p))
        return seen


def check_engine() -> None:
    """Raise RuleError unless the installed pyDatalog is the version the fast loader targets."""
    try:
        version = metadata.version("pyDatalog")
    except metadata.PackageNotFoundError as err:
        raise RuleError("pyDatalog is not installed (the reasoning floor needs it)") from err
    if version != PINNED_VERSION:
        raise RuleError(
            f"pyDatalog {version} is installed; datalog/engine.py serves facts through the "
            f"internals of {PINNED_VERSION} only"
        )


@lru_cache(maxsize=64)
def _plan(program: str) -> _Plan:
    rules = parse_program("<engine>", "program", program)
    arities: dict[str, int] = {}
    reads: dict[str, set[str]] = {}
    for rule in rules:
        atoms = [rule.head, *(b for b in rule.body if isinstance(b, Atom))]
        arities.update((a.pred, a.arity) for a in atoms)
        reads.setdefault(rule.head.pred, set()).update(a.pred for a in atoms[1:])
    return _Plan(
        rules=tuple(rules),
        stages=tuple(strata(rules)),
        arities=arities,
        reads={p: frozenset(r) for p, r in reads.items()},
    )


class _Table:
    """Rows of one predicate as engine constants, answering pyDatalog's resolver calls.

    The engine filters what a resolver returns against the literal's bound terms itself
    (`Subgoal.fact_candidate`), so a superset is correct. Nearly every lookup binds the first
    argument (the frame, or the cluster), so that index is built up front; any other bound
    position gets its index on first use and the smallest candidate list wins.
    """

    __slots__ = ("by_first", "indexes", "rows")

    def __init__(self, rows: list[tuple[Any, ...]]) -> None:
        self.rows = rows
        self.by_first: dict[int | str, list[tuple[Any, ...]]] = {}
        for row in rows:
            self.by_first.setdefault(row[0].id, []).append(row)
        self.indexes: dict[int, dict[int | str, list[tuple[Any, ...]]]] = {}

    def __call__(self, first: Any, *rest: Any) -> Sequence[tuple[Any, ...]]:
        if first.is_const():
            return self.by_first.get(first.id, ())
        best: Sequence[tuple[Any, ...]] = self.rows
        for pos, term in enumerate(rest, start=1):
            if term.is_const():
                index = self.indexes.get(pos)
                if index is None:
                    index = self._index(pos)
                hits = index.get(term.id, ())
                if len(hits) < len(best):
                    best = hits
        return best

    def _index(self, pos: int) -> dict[int | str, list[tuple[Any, ...]]]:
        index: dict[int | str, list[tuple[Any, ...]]] = {}
        for row in self.rows:
            index.setdefault(row[pos].id, []).append(row)
        self.indexes[pos] = index
        return index


@contextmanager
def collector_off() -> Iterator[None]:
    """No cyclic collection inside: the engine allocates millions of short-lived objects."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


@contextmanager
def _resolvers() -> Iterator[dict[str, _Table]]:
    """pyEngine's global resolver dict, handed out empty and restored afterwards."""
    hook: dict[str, Any] = pyEngine.Python_resolvers
    saved = dict(hook)
    hook.clear()
    try:
        yield hook
    finally:
        hook.clear()
        hook.update(saved)


def _constants(rows: Iterable[Row]) -> list[tuple[Any, ...]]:
    Const = pyEngine.Const
    return [tuple(map(Const, row)) for row in rows]


def _assert_rows(name: str, rows: Sequence[Row]) -> None:
    """Facts of a derived predicate go into the engine itself, beside its rules."""
    Const, Literal, Clause, assert_ = (
        pyEngine.Const,
        pyEngine.Literal,
        pyEngine.Clause,
        pyEngine.assert_,
    )
    for row in rows:
        assert_(Clause(Literal(name, [Const(v) for v in row]), []))


def _ask(name: str, arity: int) -> list[Row]:
    """Every answer of `name` with all arguments free (fresh tables for this one query)."""
    literal = pyEngine.Literal(name, [pyEngine.Var(f"X{i}") for i in range(arity)])
    answer = literal.ask()
    return answer if isinstance(answer, list) else []


def _row_key(row: Row) -> tuple[tuple[int, int | str], ...]:
    # ints before strs in each position: a total order over mixed rows
    return tuple((0, v) if isinstance(v, int) else (1, v) for v in row)


def _load(
    program: str, plan: _Plan, facts: Mapping[str, Sequence[Row]], hook: dict[str, _Table]
) -> int:
    derived_facts = {n: rows for n, rows in facts.items() if plan.derived(n) and rows}
    if derived_facts:  # facts beside rules change the base's predicates: load afresh
        Logic()
        _assert_rules(plan.rules)
        for name, rows in derived_facts.items():
            _assert_rows(name, rows)
    else:
        Logic(_rules_base(program))  # a copy of the parsed rules: facts never enter it
    # Every literal the engine builds by name looks its predicate up here; the weak dict's
    # pure-Python get costs about 4% of the query. This base is dropped after the window.
    Logic.tl.logic.Pred_registry = dict(Logic.tl.logic.Pred_registry)
    for name, arity in plan.arities.items():
        if not plan.derived(name):
            hook[f"{name}/{arity}"] = _Table(_constants(facts.get(name, ())))
    return sum(len(rows) for rows in facts.values())


# A comparison whose left side is a constant: Python, evaluating pyDatalog's rule text, asked
# the right side's reflected operator (`3 < X` ran as `X > 3`); the clauses built here keep
# that order, so the engine sees exactly what its text loader built.
_REFLECTED = {"<": ">", "<=": ">=", ">": "<", ">=": "<=", "==": "==", "!=": "!="}


def _assert_rules(rules: Sequence[ParsedRule]) -> None:
    """Assert each parsed rule as an engine clause, built term by term through pyEngine.

    This is what pyDatalog's own loader (`pyParser.load`) does once it has compiled and run
    the rule text as Python; building from datalog.lint's parse tree instead means no pack
    text reaches anything that compiles or runs code. A variable is one `Var` per name
    within the program, a constant `Term_of` its value, a negation the `~`-prefixed
    predicate and a comparison the literal of its operator, as in pyParser."""
    variables: dict[str, Any] = {}

    def term(t: Term) -> Any:
        if isinstance(t, Var):
            var = variables.get(t.name)
            if var is None:
                var = variables[t.name] = pyEngine.Var(t.name)
            return var
        return pyEngine.Term_of(t)

    def literal(lit: Atom | Comparison, rule: ParsedRule) -> Any:
        if isinstance(lit, Comparison):
            lhs, op, rhs = lit.lhs, lit.op, lit.rhs
            if not isinstance(lhs, Var):
                if not isinstance(rhs, Var):  # refused by the parser already
                    raise RuleError(f"comparison of two constants in: {rule.text}")
                lhs, op, rhs = rhs, _REFLECTED[op], lhs
            return pyEngine.Literal(op, [term(lhs), term(rhs)])
        name = f"~{lit.pred}" if lit.negated else lit.pred
        return pyEngine.Literal(name, [term(a) for a in lit.args])

    for rule in rules:
        clause = pyEngine.Clause(literal(rule.head, rule), [literal(b, rule) for b in rule.body])
        if not pyEngine.assert_(clause):
            raise RuleError(f"pyDatalog rejected the rules: cannot assert {rule.text}")


@lru_cache(maxsize=16)
def _rules_base(program: str) -> Any:
    """A knowledge base holding only the rules of `program`, built once per process.

    `Logic(base)` installs a shallow copy whose predicates are shared with `base`, so this
    is only sound while no fact is asserted into the copy: signal facts and answered strata
    reach the engine through resolvers instead (about 10 ms of parsing saved per window)."""
    Logic()
    _assert_rules(_plan(program).rules)
    return Logic(True)


def _evaluate(plan: _Plan, wanted: set[str], hook: dict[str, _Table]) -> dict[str, list[Row]]:
    """Answer the needed derived predicates stratum by stratum; each answered stratum is then
    served as facts (its resolver takes precedence over its rules in `Subgoal.search`)."""
    answered: dict[str, list[Row]] = {}
    for stage in plan.stages:
        todo = [p for p in stage if p in wanted]
        for pred in todo:
            answered[pred] = _ask(pred, plan.arities[pred])
        for pred in todo:
            hook[f"{pred}/{plan.arities[pred]}"] = _Table(_constants(answered[pred]))
    return answered


def run_window(
    program: str,
    facts: Mapping[str, Sequence[Row]],
    queries: Sequence[tuple[str, int]],
) -> WindowResult:
    """Answer `queries` from `program` (pyDatalog rule text) over `facts`, in a fresh base.

    `queries` are (predicate, arity) pairs; each is answered with all arguments free. The
    base is discarded afterwards: nothing of one call is seen by the next.
    """
    for name, arity in queries:
        if arity == 0:
            raise RuleError(f"query {name}: zero-arity queries are not supported")
    plan = _plan(program)
    with _ENGINE_LOCK:
        return _run_locked(program, plan, facts, queries)


def _run_locked(
    program: str,
    plan: _Plan,
    facts: Mapping[str, Sequence[Row]],
    queries: Sequence[tuple[str, int]],
) -> WindowResult:
    try:
        with collector_off(), _resolvers() as hook:
            t0 = time.perf_counter()
            n = _load(program, plan, facts, hook)
            t1 = time.perf_counter()
            answered = _evaluate(plan, plan.needed(q for q, _a in queries), hook)
            answers = {
                name: sorted(set(_lookup(name, arity, plan, answered, facts)), key=_row_key)
                for name, arity in queries
            }
            t2 = time.perf_counter()
    finally:
        Logic()  # drop the loaded base (and pyParser's thread state) before the next window
    return WindowResult(answers=answers, load_s=t1 - t0, query_s=t2 - t1, facts=n)


def _lookup(
    name: str,
    arity: int,
    plan: _Plan,
    answered: Mapping[str, list[Row]],
    facts: Mapping[str, Sequence[Row]],
) -> list[Row]:
    # a query of a signal has its facts for answers
    rows = answered[name] if plan.derived(name) else list(facts.get(name, ()))
    return [r for r in rows if len(r) == arity]
