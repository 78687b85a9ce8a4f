"""`reason`: signal facts through rule packs into derivations, one knowledge base per window.

Frame-level facts (first argument `F`) are split into windows of `frames_per_kb` frames;
facts without a frame argument go to every window. The linter guarantees rules are
frame-local, so the union over windows equals one knowledge base over the whole log
(tested). Each (pack, window) gets its own base, so packs never see each other's derived
predicates. With `workers > 1` windows run in forked processes (threads give no speed-up:
pyDatalog is pure Python under the GIL, and its state is per thread anyway).
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from datalog.engine import Row, WindowResult, check_engine, collector_off, run_window
from datalog.errors import RuleError
from datalog.pack import RulePack
from datalog.vocab import SIGNALS

FRAME_PREDICATES = frozenset(n for n, p in SIGNALS.items() if p.args and p.args[0] == "F")


@dataclass(frozen=True)
class Violation:
    """One rule firing on one claim source at one frame, with every (sub-rule, witness)."""

    rule_id: str
    frame: int
    source: str
    claimed: str
    inferred: str
    support: tuple[tuple[str, int | str], ...]  # (sub-rule id without pack, witness)


@dataclass(frozen=True)
class PackDerivation:
    pack: str
    violations: tuple[Violation, ...]  # sorted by rule, source, frame
    inferred: Mapping[int, str]  # frame -> inferred state (packs declaring `inferred` only)


@dataclass(frozen=True)
class WindowStat:
    pack: str
    first_frame: int
    facts: int
    load_s: float
    query_s: float


@dataclass(frozen=True)
class ReasonStats:
    windows: int
    facts: int
    load_s: float  # summed over windows (CPU seconds of the workers)
    query_s: float
    wall_s: float
    workers: int
    per_window: tuple[WindowStat, ...] = ()


@dataclass(frozen=True)
class Derivations:
    packs: Mapping[str, PackDerivation]
    stats: ReasonStats
    frames_per_kb: int = 2000
    params: Mapping[str, Mapping[str, int]] = field(default_factory=dict)

    def violations(self) -> list[Violation]:
        return [v for d in self.packs.values() for v in d.violations]

    def inferred_light(self) -> Mapping[int, str]:
        """Frame -> inferred light state, from the first pack that declares an inferred state."""
        for d in self.packs.values():
            if d.inferred:
                return d.inferred
        return {}


def _check_facts(facts: Mapping[str, Sequence[Row]], packs: Sequence[RulePack]) -> None:
    for pack in packs:
        for pred in pack.requires:
            rows = facts.get(pred, ())
            arity = SIGNALS[pred].arity
            bad = next((r for r in rows if len(r) != arity), None)
            if bad is not None:
                raise RuleError(
                    f"facts of {pred} (pack {pack.name}) take {arity} arguments, got {bad!r}"
                )
            if pred in FRAME_PREDICATES:
                wrong = next((r for r in rows if type(r[0]) is not int), None)
                if wrong is not None:
                    raise RuleError(f"facts of {pred}: frame must be an int, got {wrong!r}")


def split_windows(
    facts: Mapping[str, Sequence[Row]], preds: Sequence[str], frames_per_kb: int
) -> list[tuple[int, dict[str, list[Row]]]]:
    """(first frame, facts) per window that holds frame-level facts; global facts in each."""
    if frames_per_kb < 1:
        raise RuleError(f"frames_per_kb must be at least 1, got {frames_per_kb}")
    shared = {p: list(facts.get(p, ())) for p in preds if p not in FRAME_PREDICATES}
    windows: dict[int, dict[str, list[Row]]] = {}
    for pred in preds:
        if pred not in FRAME_PREDICATES:
            continue
        for row in facts.get(pred, ()):
            key = int(row[0]) // frames_per_kb
            windows.setdefault(key, {}).setdefault(pred, []).append(row)
    return [(key * frames_per_kb, {**shared, **windows[key]}) for key in sorted(windows)]


def _queries(pack: RulePack) -> list[tuple[str, int]]:
    queries = [(r.head, 4) for r in pack.rule_specs]
    if pack.inferred:
        queries.append((pack.inferred, 2))
    return queries


Task = tuple[str, dict[str, list[Row]], list[tuple[str, int]]]

# The tasks of the `reason` call in progress, for forked workers: they inherit this list with
# the parent's memory and receive only an index, so no window's facts are pickled to them.
_FORKED_TASKS: list[Task] = []


def _run_task(task: Task) -> WindowResult:
    program, facts, queries = task
    return run_window(program, facts, queries)


def _run_forked(index: int) -> WindowResult:
    return _run_task(_FORKED_TASKS[index])


def _worker_signals() -> None:
    """A forked worker ends quietly on SIGTERM, from its pool or from a scheduler that signals
    the whole process group: the parent's handler (the CLI turns SIGTERM into KeyboardInterrupt)
    would print a traceback per worker, and dying on the spot (SIG_DFL) can leave the pool's
    task-queue lock held, on which the parent's `terminate` then waits forever. SystemExit
    unwinds the lock and prints nothing. Ctrl-C, which reaches every process of the terminal's
    group, is the parent's to act on: it ends the pool.

    A worker also ends when the process that made its pool (`_parent`, set before the fork)
    dies, kill -9 included, where nobody is left to end the pool: Linux sends it SIGTERM then
    (PR_SET_PDEATHSIG), elsewhere a thread looks for the parent every ORPHAN_POLL_S; a parent
    already gone by the time this runs ends it at once."""
    signal.signal(signal.SIGTERM, _exit_quietly)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = _parent
    if parent is None:  # not forked by _run_all
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
        return
    if not _ask_parent_death_signal():
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    if os.getppid() != parent:  # it died before the signal was asked for
        os._exit(128 + signal.SIGTERM)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)  # blocked since the fork


# Blocked while the pool forks its workers: a signal in that window would reach a worker that
# still has the parent's handlers (a KeyboardInterrupt in its start-up, a pool that replaces
# it while the parent ends the pool), or interrupt the parent halfway through creating the
# pool (workers no one ends). Workers unblock them once their own handlers are in place; the
# parent as soon as the pool is whole, inside the `with` that ends it.
_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}

_parent: int | None = None  # the process that forks the pool; a worker inherits it
_PR_SET_PDEATHSIG = 1  # linux/prctl.h
ORPHAN_POLL_S = 1.0  # where there is no parent-death signal: how often the parent is looked for


def _exit_quietly(signum: int, frame: object) -> None:
    if _parent is not None and os.getppid() != _parent:
        # orphaned: no pool is left to hand out work or take an answer, and a worker writes
        # nothing, so there is nothing to unwind (a queue lock it holds dies with it)
        os._exit(128 + signum)
    raise SystemExit(128 + signum)


# The same two helpers as audit.run.interrupt's, on purpose: datalog imports nothing from the
# project, and interrupt importing them from here would load the whole datalog package
# (1.5 s) before the CLI can handle a stop signal.
def _ask_parent_death_signal() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (AttributeError, OSError):
        return False
    return bool(prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) == 0)


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(ORPHAN_POLL_S)
    os.kill(os.getpid(), signal.SIGTERM)


def _run_all(tasks: list[Task], workers: int) -> list[WindowResult]:
    if workers <= 1 or len(tasks) <= 1:
        return [_run_task(t) for t in tasks]
    global _parent
    ctx = multiprocessing.get_context("fork")
    _FORKED_TASKS[:] = tasks
    _parent = os.getpid()
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
    try:
        try:
            pool = ctx.Pool(min(workers, len(tasks)), initializer=_worker_signals)
        except BaseException:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
            raise
        with pool:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a pending Ctrl-C lands here
            return pool.map(_run_forked, range(len(tasks)), chunksize=1)
    finally:
        _FORKED_TASKS.clear()


def _pack_derivation(pack: RulePack, results: Sequence[WindowResult]) -> PackDerivation:
    grouped: dict[tuple[str, str, int], list[tuple[str, int | str]]] = {}
    inferred: dict[int, str] = {}
    for result in results:
        for spec in pack.rule_specs:
            for f, s, sub, w in result.answers.get(spec.head, ()):
                grouped.setdefault((spec.id, str(s), int(f)), []).append((str(sub), w))
        if pack.inferred:
            for f, state in result.answers.get(pack.inferred, ()):
                inferred[int(f)] = str(state)
    specs = {r.id: r for r in pack.rule_specs}
    violations = tuple(
        Violation(
            rule_id=rid,
            frame=f,
            source=s,
            claimed=specs[rid].claimed,
            inferred=specs[rid].inferred,
            support=tuple(sorted(set(sup), key=str)),
        )
        for (rid, s, f), sup in sorted(grouped.items())
    )
    return PackDerivation(pack.name, violations, dict(sorted(inferred.items())))


def reason(
    facts: Mapping[str, Sequence[Row]],
    packs: Sequence[RulePack],
    *,
    frames_per_kb: int = 2000,
    workers: int = 1,
) -> Derivations:
    """Run every pack over `facts` (predicate -> rows) in windows of `frames_per_kb` frames."""
    check_engine()
    with collector_off():  # the parent's split and merge allocate a tuple per fact, no cycles
        return _reason(facts, packs, frames_per_kb, workers)


def _reason(
    facts: Mapping[str, Sequence[Row]], packs: Sequence[RulePack], frames_per_kb: int, workers: int
) -> Derivations:
    _check_facts(facts, packs)
    t0 = time.perf_counter()
    tasks: list[Task] = []
    owners: list[tuple[RulePack, int]] = []
    for pack in packs:
        for first, window in split_windows(facts, pack.requires, frames_per_kb):
            tasks.append((pack.program, window, _queries(pack)))
            owners.append((pack, first))
    results = _run_all(tasks, workers)
    per_pack = {
        p.name: _pack_derivation(p, [r for (o, _f), r in zip(owners, results) if o is p])
        for p in packs
    }
    stats = ReasonStats(
        windows=len(results),
        facts=sum(r.facts for r in results),
        load_s=sum(r.load_s for r in results),
        query_s=sum(r.query_s for r in results),
        wall_s=time.perf_counter() - t0,
        workers=workers,
        per_window=tuple(
            WindowStat(o.name, first, r.facts, r.load_s, r.query_s)
            for (o, first), r in zip(owners, results)
        ),
    )
    params = {p.name: dict(p.params) for p in packs}
    return Derivations(per_pack, stats, frames_per_kb, params)
