"""The one pyDatalog adapter: a fresh knowledge base per window, facts in, answers out.

pyDatalog keeps its knowledge base in per-thread global state (`Logic.tl.logic`), so every
call here starts from `Logic()` (a fresh, empty base for this thread) and nothing of it
escapes: callers pass plain tuples and get plain tuples back. Facts are loaded through the
engine's own `pyEngine.assert_` with pre-built `Const` terms (about 9 µs a fact here against
about 86 µs for `pyDatalog.assert_fact`, see notes/datalog-engines.md); that reaches into the
engine's internals, hence the pinned version and `check_engine()`. The cyclic garbage
collector is switched off around load and query (2.5 to 3x on this workload).
"""

from __future__ import annotations

import gc
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import metadata

from pyDatalog import Logic, pyDatalog, pyEngine, pyParser

from datalog.errors import RuleError

PINNED_VERSION = "0.22.4"

Row = tuple[int | str, ...]


@dataclass(frozen=True)
class WindowResult:
    """Answers of one knowledge base: query predicate -> rows, and what it cost."""

    answers: dict[str, list[Row]]
    load_s: float
    query_s: float
    facts: int


def check_engine() -> None:
    """Raise RuleError unless the installed pyDatalog is the version the fast loader targets."""
    try:
        version = metadata.version("pyDatalog")
    except metadata.PackageNotFoundError as err:
        raise RuleError("pyDatalog is not installed (the reasoning floor needs it)") from err
    if version != PINNED_VERSION:
        raise RuleError(
            f"pyDatalog {version} is installed; datalog/engine.py loads facts through the "
            f"internals of {PINNED_VERSION} only"
        )


@contextmanager
def _collector_off() -> Iterator[None]:
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def _assert_rows(name: str, rows: Sequence[Row]) -> int:
    # Const objects are interned by value in pyEngine, so building them per row is cheap.
    Const, Literal, Clause, assert_ = (
        pyEngine.Const,
        pyEngine.Literal,
        pyEngine.Clause,
        pyEngine.assert_,
    )
    for row in rows:
        assert_(Clause(Literal(name, [Const(v) for v in row]), []))
    return len(rows)


def _query(name: str, arity: int) -> list[Row]:
    if arity == 0:
        raise RuleError(f"query {name}: zero-arity queries are not supported")
    variables = ", ".join(f"X{i}" for i in range(arity))
    answer = pyDatalog.ask(f"{name}({variables})")
    if answer is None:
        return []
    return sorted(set(answer.answers), key=_row_key)


def _row_key(row: Row) -> tuple[tuple[int, int | str], ...]:
    # ints before strs in each position: a total order over mixed rows
    return tuple((0, v) if isinstance(v, int) else (1, v) for v in row)


def run_window(
    program: str,
    facts: Mapping[str, Sequence[Row]],
    queries: Sequence[tuple[str, int]],
) -> WindowResult:
    """Load `program` (pyDatalog rule text) and `facts` into a fresh base; answer `queries`.

    `queries` are (predicate, arity) pairs; each is asked with all arguments free. The base is
    discarded afterwards (the next call's `Logic()` replaces it).
    """
    Logic()  # a fresh, empty knowledge base for this thread
    try:
        with _collector_off():
            t0 = time.perf_counter()
            try:
                pyParser.load(program, newglobals={})
            except Exception as err:  # pyDatalog raises bare Exceptions and its own errors
                raise RuleError(f"pyDatalog rejected the rules: {err}") from err
            n = sum(_assert_rows(name, rows) for name, rows in facts.items() if rows)
            t1 = time.perf_counter()
            answers = {name: _query(name, arity) for name, arity in queries}
            t2 = time.perf_counter()
    finally:
        Logic()  # drop the loaded base so memory is released before the next window
        pyParser.clear()
    return WindowResult(answers=answers, load_s=t1 - t0, query_s=t2 - t1, facts=n)
