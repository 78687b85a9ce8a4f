"""Benchmark of the reasoning floor: pyDatalog windows against clingo on the same facts.

Synthetic signal facts for a traffic-light approach cycle (queue at red, drive through at
green, cross flow, a blocker now and then) and lane-change clusters, with label errors
injected. Prints load/query seconds per window, peak RSS, and clingo's time on the same
rules (written in ASP below, with the packs' default parameters); checks both engines find
the same violations.

    python bench/bench_reasoning.py --frames 6000 100000 --workers 2
"""

from __future__ import annotations

import argparse
import random
import resource
import statistics
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import clingo

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout
from datalog import load_pack, reason

Facts = dict[str, list[tuple[int | str, ...]]]
LABELS = "/labels/traffic_light"
OBJECTS = "/perception/objects"


def synthetic_facts(n_frames: int, seed: int = 7) -> Facts:
    """A 300-frame light cycle: 120 red (queue), 150 green (drive), 30 no light."""
    rng = random.Random(seed)
    facts: Facts = {
        k: []
        for k in (
            "claim_light",
            "governed",
            "ego_waiting",
            "ego_proceeds",
            "lead_stopped",
            "lead_proceeds",
            "blocker_ahead",
            "cross_flow",
            "cross_moving",
            "ego_in_cluster",
            "object_source",
            "lane_change_cluster",
            "cluster_junction_dist",
            "merge_ahead",
            "claimed_object_ahead",
        )
    }
    facts["object_source"] = [(OBJECTS,), ("/labels/objects",)]
    cluster = 0
    for f in range(n_frames):
        phase, cycle = f % 300, f // 300
        lead = 1000 + cycle
        if phase < 120:
            facts["governed"].append((f, 1 + cycle % 4, 300))
            facts["ego_waiting"].append((f, 300 + rng.randrange(200)))
            facts["lead_stopped"].append((f, lead, rng.randrange(-100, 500)))
            state = "green" if cycle % 5 == 0 and phase < 40 else "red"  # injected errors
            facts["claim_light"].append((f, LABELS, state))
            if phase >= 60:
                facts["cross_flow"].append((f, 10_000 + cycle, 2 + rng.randrange(5)))
            if phase % 50 == 7:
                facts["blocker_ahead"].append((f, 5000 + f, 200))
        elif phase < 270:
            facts["governed"].append((f, 1 + cycle % 4, 800))
            facts["ego_proceeds"].append((f, 800, 600 + rng.randrange(600)))
            if phase < 200:
                facts["lead_proceeds"].append((f, lead, 900))
            state = "red" if cycle % 7 == 3 and phase > 240 else "green"
            facts["claim_light"].append((f, LABELS, state))
            if phase > 260:
                facts["cross_moving"].append((f, 20_000 + f, 300))
        if cycle % 3 == 1 and 100 <= phase < 130:
            c = 30_000 + cycle
            facts["lane_change_cluster"].append((f, c, "change_lane_left", 2 + cycle % 4))
            if phase == 100:
                cluster += 1
                facts["cluster_junction_dist"].append((c, rng.choice([1500, 6000, 9000])))
                if cluster % 4 == 0:
                    facts["merge_ahead"].append((c, 4000))
            if cycle % 2 == 0:
                facts["claimed_object_ahead"].append((f, "/labels/objects", c, 1))
    return facts


# The same rules in ASP: translated from the packs' own text (bench/asp.py), so the two
# engines cannot drift apart.
SHOW = (
    "#show green_contradicted/4. #show red_contradicted/4. #show missed_obstacle/4.\n"
    "#show inferred_light/2.\n"
)


def asp_rules() -> str:
    from asp import to_asp

    return "".join(to_asp(load_pack(name).program) for name in ("traffic_light", "obstacle"))


def _asp_term(value: int | str) -> str:
    return str(value) if isinstance(value, int) else '"' + value.replace('"', '\\"') + '"'


def clingo_run(
    facts: Mapping[str, Sequence[tuple[int | str, ...]]],
) -> tuple[float, set[tuple[object, ...]]]:
    t0 = time.perf_counter()
    lines = [
        f"{name}({','.join(_asp_term(v) for v in row)})."
        for name, rows in facts.items()
        for row in rows
    ]
    ctl = clingo.Control(["--warn=none"])
    ctl.add("base", [], "\n".join(lines) + "\n" + asp_rules() + SHOW)
    ctl.ground([("base", [])])
    found: set[tuple[object, ...]] = set()

    def on_model(model: clingo.Model) -> None:
        for sym in model.symbols(shown=True):
            if sym.name != "inferred_light":
                args = tuple(
                    a.number if a.type == clingo.SymbolType.Number else a.string
                    for a in sym.arguments
                )
                found.add((sym.name, *args))

    ctl.solve(on_model=on_model)
    return time.perf_counter() - t0, found


def peak_rss_mb() -> tuple[float, float]:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return own, children


def bench(n_frames: int, workers: int, frames_per_kb: int) -> None:
    facts = synthetic_facts(n_frames)
    packs = [load_pack("traffic_light"), load_pack("obstacle")]
    n_facts = sum(len(r) for r in facts.values())
    t0 = time.perf_counter()
    der = reason(facts, packs, frames_per_kb=frames_per_kb, workers=workers)
    wall = time.perf_counter() - t0
    st = der.stats
    loads = [w.load_s for w in st.per_window]
    queries = [w.query_s for w in st.per_window]
    own, children = peak_rss_mb()
    heads = {r.id: r.head for p in packs for r in p.rule_specs}
    mine = {
        (heads[v.rule_id], v.frame, v.source, sub, w)
        for v in der.violations()
        for sub, w in v.support
    }
    c_s, theirs = clingo_run(facts)
    print(
        f"frames {n_frames}: {n_facts} facts, {st.windows} windows of {frames_per_kb} frames, "
        f"{workers} workers"
    )
    print(
        f"  pyDatalog wall {wall:.2f} s; load {st.load_s:.2f} s, query {st.query_s:.2f} s "
        f"(summed over windows)"
    )
    print(
        f"  per window: load mean {statistics.mean(loads):.3f} s max {max(loads):.3f} s; "
        f"query mean {statistics.mean(queries):.3f} s max {max(queries):.3f} s"
    )
    print(f"  peak RSS: parent {own:.0f} MB, largest worker {children:.0f} MB")
    print(f"  violations: {len(der.violations())} (frame, source, rule); witness rows {len(mine)}")
    print(
        f"  clingo {c_s:.2f} s; pyDatalog/clingo = {wall / c_s:.1f}x; "
        f"same witness rows: {mine == theirs}"
    )
    if mine != theirs:
        print(
            f"  only pyDatalog: {sorted(mine - theirs)[:5]}; only clingo: "
            f"{sorted(theirs - mine)[:5]}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, nargs="+", default=[6000, 100_000])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--frames-per-kb", type=int, default=2000)
    args = parser.parse_args()
    for n in args.frames:
        bench(n, args.workers, args.frames_per_kb)


if __name__ == "__main__":
    main()
