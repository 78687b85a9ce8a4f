"""End-to-end audit benchmark: a 10-minute, 10 Hz SUMO log with 100 vehicles, no neural models.

    python bench/bench_audit.py [--duration 600] [--vehicles 100] [--workers 2]

Simulates the log once (cached under bench/.cache/), audits it with `audit_bag` (the
pipeline the CLI runs) and writes its reports, then reports the stage times (ingest,
clustering, signal facts, fact loading, query), the peak memory, and runs the same rule
packs on the same facts in clingo (rules translated from the packs' text by bench/asp.py),
checking that both engines find the same violations. Targets (issue 3): <= 60 s end to end,
<= 2 GB peak.
"""

from __future__ import annotations

import argparse
import dataclasses
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

from asp import to_asp  # noqa: E402

from audit.config import AuditConfig  # noqa: E402
from audit.ingest import read_log  # noqa: E402
from audit.run.pipeline import audit_bag, write_options  # noqa: E402
from audit.signals import build_clusters, build_events, build_facts  # noqa: E402
from datalog import load_pack  # noqa: E402
from reports import write_reports  # noqa: E402


def ensure_log(duration_s: float, vehicles: int, seed: int) -> tuple[Path, float]:
    from audit.sim import SimConfig, simulate

    cache = ROOT / "bench" / ".cache"
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f"town_{int(duration_s)}s_{vehicles}v_seed{seed}.bag"
    if path.exists():
        return path, 0.0
    t0 = time.perf_counter()
    simulate(
        SimConfig(
            scenario="intersection",
            vehicles=vehicles,
            duration_s=duration_s,
            seed=seed,
            out=path,
            container="bag",
        )
    )
    return path, time.perf_counter() - t0


def peak_rss_mb() -> tuple[float, float]:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return own, children


def clingo_violations(facts: dict[str, list[tuple[int | str, ...]]], programs: list[str]):
    import clingo

    def term(v: int | str) -> str:
        return str(v) if isinstance(v, int) else '"' + v.replace('"', '\\"') + '"'

    t0 = time.perf_counter()
    text = "\n".join(
        f"{name}({','.join(term(v) for v in row)})." for name, rows in facts.items() for row in rows
    )
    shown = "#show green_contradicted/4. #show red_contradicted/4. #show missed_obstacle/4.\n"
    found: set[tuple[object, ...]] = set()
    for program in programs:
        ctl = clingo.Control(["--warn=none"])
        ctl.add("base", [], text + "\n" + to_asp(program) + shown)
        ctl.ground([("base", [])])

        def on_model(model: clingo.Model) -> None:
            for sym in model.symbols(shown=True):
                found.add(
                    (
                        sym.name,
                        *(
                            a.number if a.type == clingo.SymbolType.Number else a.string
                            for a in sym.arguments
                        ),
                    )
                )

        ctl.solve(on_model=on_model)
    return time.perf_counter() - t0, found


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--vehicles", type=int, default=100)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--perception",
        action="store_true",
        help="also run the traffic-light model on every camera frame (issue 4: <= 3 min)",
    )
    args = ap.parse_args()

    path, sim_s = ensure_log(args.duration, args.vehicles, args.seed)
    size_mb = path.stat().st_size / 1e6
    print(
        f"log: {path.name}, {size_mb:.1f} MB" + (f", simulated in {sim_s:.1f} s" if sim_s else "")
    )

    cfg = dataclasses.replace(AuditConfig(), workers=args.workers)
    if args.perception:
        cfg = dataclasses.replace(cfg, perception=dataclasses.replace(cfg.perception, enabled=True))
    t0 = time.perf_counter()
    result = audit_bag(path, cfg)
    with tempfile.TemporaryDirectory() as out:
        write_reports(Path(out), result.report, options=write_options(cfg))
    total = time.perf_counter() - t0
    own, children = peak_rss_mb()
    laps = result.timings_s
    stats = result.report.summary["reasoning_stats"]
    print(
        f"audit end to end: {total:.1f} s for {result.n_frames} frames "
        f"({len(result.findings)} findings), workers={args.workers}"
    )
    for name in (
        "rules_load", "ingest", "perception", "clustering", "signals", "reasoning", "findings"
    ):  # fmt: skip
        if name not in laps:
            continue
        print(f"  {name:<11} {laps[name]:7.2f} s")
    print(
        f"  reasoning: {stats['facts']} facts in {stats['windows']} windows; fact loading "
        f"{stats['load_s']:.2f} s, query {stats['query_s']:.2f} s (summed over windows), "
        f"wall {stats['wall_s']:.2f} s"
    )
    print(f"  reports + pictures {total - sum(laps.values()):.2f} s")
    print(f"peak RSS: audit process {own:.0f} MB, largest reasoning worker {children:.0f} MB")

    if args.perception:
        return  # the clingo comparison runs on the rules' facts without perception
    # the same rules on the same facts in clingo
    tables = read_log(path, cfg.topics, tolerance_ms=cfg.align.tolerance_ms)
    events = build_events(tables, cfg.signals)
    clusters = build_clusters(events, tables, cfg.clusters)
    facts = build_facts(tables, events, clusters, cfg.signals)
    packs = [load_pack(name) for name in cfg.rules]
    c_s, theirs = clingo_violations(facts, [p.program for p in packs])
    heads = {r.id: r.head for p in packs for r in p.rule_specs}
    from datalog import reason

    der = reason(facts, packs, frames_per_kb=cfg.frames_per_kb, workers=args.workers)
    mine = {
        (heads[v.rule_id], v.frame, v.source, sub, w)
        for v in der.violations()
        for sub, w in v.support
    }
    print(
        f"clingo on the same {stats['facts']} facts: {c_s:.2f} s; pyDatalog reasoning wall "
        f"{stats['wall_s']:.2f} s = {stats['wall_s'] / c_s:.1f}x clingo; "
        f"same violations: {mine == theirs} ({len(mine)} witness rows)"
    )


if __name__ == "__main__":
    main()
