"""Frame-level macro-F1 of behaviour events against SUMO ground truth, on held-out bags.

    python bench/eval_behaviour.py [--seeds 401 402 403] [--duration 90] [--vehicles 120]
    python bench/eval_behaviour.py --bags a.bag b.bag      # bags with <stem>.behaviours.csv
    python bench/eval_behaviour.py --cache bench/.cache/behaviour --weights-dir my_weights/

Simulates grid-network intersection bags (the behaviour model was trained on random and
spider networks, seeds 301-305: perception/weights/README.md), then scores, per bag and
pooled, (a) the trajectory events of `audit.signals.build_events` and (b) the behaviour
model's events of `audit.signals.model_events.model_events`. Every ground-truth (track,
frame) of `<stem>.behaviours.csv` is one sample; STOP counts as lane_follow; macro-F1 is the
mean F1 over the six paper classes present in truth or prediction (audit.sim.truth).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pandas as pd

from audit.config import AuditConfig
from audit.ingest import read_log
from audit.signals import build_events
from audit.signals.model_events import EVERY_FRAMES, model_events
from audit.sim import SimConfig, simulate
from audit.sim.truth import FrameScore, behaviours_path, read_behaviours, score_frames
from datalog.vocab import PAPER_BEHAVIOURS

BAG_STRIDE = 1_000_000  # pooled scoring keeps tracks of different bags apart


def _simulate(folder: Path, seeds: list[int], duration_s: float, vehicles: int) -> list[Path]:
    bags = []
    for seed in seeds:
        cached = folder / f"heldout_grid_{seed}.bag"
        if cached.exists() and behaviours_path(cached).exists():
            bags.append(cached)
            continue
        cfg = SimConfig(
            scenario="intersection",
            network="grid",
            vehicles=vehicles,
            duration_s=duration_s,
            seed=seed,
            flip_rate_per_min=0.0,
            camera=False,  # the behaviour model reads trajectories, not images
            out=folder / f"heldout_grid_{seed}.bag",
        )
        bags.append(simulate(cfg)[0])
    return bags


def _table(name: str, scores: dict[str, FrameScore]) -> str:
    heads = ["source", "samples", "acc", "macro-F1", *(b.value for b in PAPER_BEHAVIOURS)]
    lines = [f"## {name}", "", "| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for source, s in scores.items():
        cells = [source, str(s.samples), f"{s.accuracy:.3f}", f"{s.macro_f1:.3f}"]
        cells += [f"{s.f1[b.value]:.3f}" for b in PAPER_BEHAVIOURS]
        lines.append("| " + " | ".join(cells) + " |")
    support = ", ".join(f"{k} {v}" for k, v in next(iter(scores.values())).support.items())
    return "\n".join([*lines, "", f"truth support: {support}", ""])


def _offset(events: pd.DataFrame, b: int) -> pd.DataFrame:
    return events.assign(track_id=events["track_id"] + b * BAG_STRIDE)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--bags", nargs="*", type=Path, default=[], help="score these instead")
    ap.add_argument("--seeds", nargs="+", type=int, default=[401, 402, 403])
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--vehicles", type=int, default=120)
    ap.add_argument("--every-frames", type=int, default=EVERY_FRAMES)
    ap.add_argument("--model", default="behaviour_resnext")
    ap.add_argument("--weights-dir", type=Path, help="weights of `audit train --out DIR`")
    ap.add_argument("--cache", type=Path, help="simulate into (and reuse) this folder")
    args = ap.parse_args()

    import perception  # local: the only torch user

    perception.set_threads(1)  # faster than 2 on the shared 2-core machine (bench_perception)
    model = perception.load_behaviour_model(args.model, args.weights_dir)
    cfg = AuditConfig()
    pooled: dict[str, list[pd.DataFrame]] = {"truth": [], "trajectory": [], "model": []}
    with tempfile.TemporaryDirectory(prefix="eval-behaviour-") as tmp:
        t0 = time.perf_counter()
        folder = args.cache or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        bags = args.bags or _simulate(folder, args.seeds, args.duration, args.vehicles)
        print(f"bags ready in {time.perf_counter() - t0:.1f} s\n")
        for b, bag in enumerate(bags):
            tables = read_log(bag, cfg.topics)
            truth = read_behaviours(behaviours_path(bag))
            t0 = time.perf_counter()
            trajectory = build_events(tables, cfg.signals)
            t1 = time.perf_counter()
            predicted = model_events(tables, cfg, model, every_frames=args.every_frames)
            t2 = time.perf_counter()
            scores = {
                "trajectory": score_frames(truth, trajectory),
                "model": score_frames(truth, predicted),
            }
            print(_table(f"{bag.name} ({tables.n_frames} frames)", scores))
            print(f"time: build_events {t1 - t0:.2f} s, model_events {t2 - t1:.2f} s\n")
            for key, table in (("truth", truth), ("trajectory", trajectory), ("model", predicted)):
                pooled[key].append(_offset(table, b))
    truth_all = pd.concat(pooled["truth"], ignore_index=True)
    overall = {
        src: score_frames(truth_all, pd.concat(pooled[src], ignore_index=True))
        for src in ("trajectory", "model")
    }
    print(_table(f"overall ({len(bags)} bags, samples pooled)", overall))


if __name__ == "__main__":
    main()
