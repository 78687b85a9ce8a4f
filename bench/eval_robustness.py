"""Robustness matrix: incident precision and recall per world axis and level, on logs whose seeds
were chosen before any tuning and are never used to tune.

    python bench/eval_robustness.py [--set matrix|random|dev] [--cells AXIS=LEVEL,...] [--jobs 2]

Each cell of the matrix changes one axis of `audit simulate`'s world (docs/simulate.md) from
the baseline (`lane_box` 30 m, SUMO's default drivers, 85 % cars, the default ego, the default
light program, clean objects, 10 Hz) and holds:

- 5 intersection logs (grid, 100 vehicles, 60 s; label flips) for the traffic_light pack
  (10 from `matrix5` on),
- 5 obstacle logs (60 s; the obstacle left out of the labels) for the obstacle pack (10 from
  `matrix5` on, on a busier road: `--obstacle-flow 12`),
- 2 clean logs (no flip; the obstacle labelled), which must give zero findings.

Seeds (declared on 2026-12-17, before this matrix was first run or anything tuned on it):

- `matrix`: 2001-2005 for the logs with errors, 2101-2102 for the clean ones, in every cell;
- `random`: the untouched randomized set (`--randomize`), intersection and obstacle seeds
  3001-3010, clean seeds 3101-3104; scored once, at the end;
- `dev`: seeds 1001-1005 / 1101-1102 in every cell, the only logs tuning may look at.
- `matrix2` and `random2` (declared on 2026-12-17 after `matrix` and `random` had been scored
  once and one failure class seen on them had been fixed, so those two sets are no longer
  untouched): seeds 4001-4005 / 4101-4102 in every cell, and randomized seeds 5001-5010 /
  5101-5104; scored once, after that fix.
- `matrix3` and `random3` (declared on 2026-12-20, before any log of them was simulated, when
  `matrix2` and `random2` had been scored once and were about to be diagnosed, so those two
  are no longer untouched either): seeds 6001-6005 / 6101-6102 in every cell, and randomized
  seeds 7001-7010 / 7101-7104; scored once, at the end of that work.
- `matrix4` and `random4` (declared on 2026-12-20, before any log of them was simulated, after
  `matrix3` and `random3` had been scored once and `matrix3`'s misses were about to be
  diagnosed): seeds 8001-8005 / 8101-8102 in every cell, and randomized seeds 9001-9010 /
  9101-9104; scored once, at the end of that work.
- `matrix5` and `random5` (declared on 2026-12-21, before any log of them was simulated, when
  `matrix4`'s three cells under the bar (drivers=krauss, ego_style=cautious, rate=20hz) were
  about to be diagnosed): 10 intersection logs per cell (seeds 10001-10010) and 10 obstacle
  logs per cell (the same seeds, with `--obstacle-flow 12`: a busy road, so that most cells
  hold several evidenced obstacle misses), clean seeds 10101-10102; randomized seeds
  11001-11010 / 11101-11104 (the randomized world draws its own obstacle flow, 0-24 per
  minute). Scored once, at the end of that work.
- `random6` (declared on 2026-12-21 before any of its logs was simulated, when `random5` had
  been scored once and its two false findings were about to be fixed): randomized seeds
  12001-12010 / 12101-12104. Scored once, with the final code of that session.

Per cell and pack: errors, errors with evidence (simulator truth, never the rules), findings,
tp, fp, fn, excused, incident precision and recall (evidence), the share of errors with
evidence (a cell without evidence shows as such), and the findings on clean logs. Logs are
simulated once and cached under --out.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
PACKS = ("traffic_light", "obstacle")

# axis -> level -> extra `audit simulate` arguments; the first level of every axis is the
# baseline (the same logs), listed once as ("baseline", "default")
AXES: dict[str, dict[str, list[str]]] = {
    "light_layout": {
        "lane_box_30": [],
        "lane_box_10": ["--trigger-depth", "10", "--claim-range", "60"],
        "lane_box_50": ["--trigger-depth", "50"],
        "carla": ["--light-layout", "carla"],
        "none": ["--light-layout", "none"],
    },
    "drivers": {
        "sumo_default": [],
        "krauss": ["--driver-model", "krauss"],
        "idm": ["--driver-model", "idm"],
        "mixed": ["--driver-model", "mixed"],
    },
    "vehicle_mix": {"default": [], "varied": ["--vehicle-mix", "varied"]},
    "ego_style": {
        "default": [],
        "cautious": ["--ego-style", "cautious"],
        "assertive": ["--ego-style", "assertive"],
    },
    "light_program": {
        "default": [],
        "short_cycle": ["--light-cycle", "30", "--yellow", "2"],
        "long_cycle": ["--light-cycle", "90", "--yellow", "4"],
    },
    "objects": {"clean": [], "tracker": ["--tracker-noise", "tracker"]},
    "rate": {"10hz": [], "20hz": ["--rate-hz", "20"]},
}

SEEDS = {
    "matrix": {"errors": range(2001, 2006), "clean": range(2101, 2103)},
    "dev": {"errors": range(1001, 1006), "clean": range(1101, 1103)},
    "random": {"errors": range(3001, 3011), "clean": range(3101, 3105)},
    "matrix2": {"errors": range(4001, 4006), "clean": range(4101, 4103)},
    "random2": {"errors": range(5001, 5011), "clean": range(5101, 5105)},
    "matrix3": {"errors": range(6001, 6006), "clean": range(6101, 6103)},
    "random3": {"errors": range(7001, 7011), "clean": range(7101, 7105)},
    "matrix4": {"errors": range(8001, 8006), "clean": range(8101, 8103)},
    "random4": {"errors": range(9001, 9011), "clean": range(9101, 9105)},
    "matrix5": {"errors": range(10001, 10011), "clean": range(10101, 10103)},
    "random5": {"errors": range(11001, 11011), "clean": range(11101, 11105)},
    "random6": {"errors": range(12001, 12011), "clean": range(12101, 12105)},
}
# extra `audit simulate` arguments of a set's obstacle logs (sets before matrix5: none)
OBSTACLE_EXTRA = {"matrix5": ["--obstacle-flow", "12"]}
RANDOMIZED = ("random", "random2", "random3", "random4", "random5", "random6")
INTERSECTION = ["--scenario", "intersection", "--network", "grid", "--vehicles", "100"]
OBSTACLE = ["--scenario", "obstacle", "--obstacle", "vehicle", "--vehicles", "100"]
CLEAN = ["--flip-rate", "0", "--keep-obstacle-label"]
COMMON = ["--duration", "60", "--no-camera", "--quiet"]


def cells() -> dict[str, list[str]]:
    """cell name -> extra arguments: the baseline once, then every other level of every axis."""
    out = {"baseline": []}
    for axis, levels in AXES.items():
        for i, (level, extra) in enumerate(levels.items()):
            if i:
                out[f"{axis}={level}"] = extra
    return out


def logs_of(
    cell_args: list[str], seeds: dict[str, range], randomize: bool, obstacle_extra: list[str]
) -> dict[str, list[str]]:
    """log name -> full `audit simulate` arguments for one cell."""
    extra = [*cell_args, *(["--randomize"] if randomize else [])]
    obstacle = [*OBSTACLE, *obstacle_extra]
    out: dict[str, list[str]] = {}
    for s in seeds["errors"]:
        out[f"tl_{s}"] = [*INTERSECTION, "--seed", str(s), *extra, *COMMON]
        out[f"ob_{s}"] = [*obstacle, "--seed", str(s), *extra, *COMMON]
    for i, s in enumerate(seeds["clean"]):
        scenario = INTERSECTION if i % 2 == 0 else obstacle
        out[f"clean_{s}"] = [*scenario, "--seed", str(s), *CLEAN, *extra, *COMMON]
    return out


def simulate(folder: Path, name: str, args: list[str]) -> Path | None:
    path = folder / f"{name}.bag"
    if not path.exists():
        cmd = [sys.executable, "-m", "audit", "simulate", *args, "--out", str(path)]
        done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if done.returncode != 0:
            print(f"  {folder.name}/{name}: simulate failed: {done.stderr.strip()}", flush=True)
            return None
    return path


def evaluate(folder: Path, bags: list[Path], config: Path | None) -> pd.DataFrame | None:
    out = folder / "eval"
    cmd = [sys.executable, "-m", "audit", "eval", *map(str, bags), "--out", str(out), "--quiet"]
    if config:
        cmd += ["--config", str(config)]
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if done.returncode != 0 or not (out / "eval.csv").exists():
        print(f"  {folder.name}: audit eval failed: {done.stderr.strip()}", flush=True)
        return None
    return pd.read_csv(out / "eval.csv")


def score_row(name: str, pack: str, t: pd.DataFrame, clean_findings: int) -> dict[str, object]:
    """One row of the matrix from per-log eval rows (or cell rows) of one pack."""
    tp, fp, fn = (int(t[c].sum()) for c in ("tp", "fp", "fn"))
    errors, evidence = int(t["errors"].sum()), int(t["errors_evidence"].sum())
    return {
        "cell": name,
        "pack": pack,
        "logs": int(t["logs"].sum()) if "logs" in t else int(t["bag"].nunique()),
        "errors": errors,
        "errors_evidence": evidence,
        "evidence_share": evidence / errors if errors else float("nan"),
        "findings": int(t["findings"].sum()),
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "excused": int(t["excused"].sum()),
        "precision": tp / (tp + fp) if tp + fp else float("nan"),
        "recall": tp / (tp + fn) if tp + fn else float("nan"),
        "clean_findings": clean_findings,
    }


def cell_rows(name: str, table: pd.DataFrame) -> list[dict[str, object]]:
    per_log = table[(table["bag"] != "(total)") & (table["source"] == "(all)")]
    is_clean = per_log["bag"].astype(str).str.startswith("clean_")
    clean = per_log[is_clean]
    return [
        score_row(
            name,
            pack,
            per_log[(per_log["pack"] == pack) & ~is_clean],
            int(clean[clean["pack"] == pack]["findings"].sum()),
        )
        for pack in PACKS
    ]


def pooled(rows: pd.DataFrame) -> pd.DataFrame:
    return pd.DataFrame(
        [
            score_row("(pooled)", pack, t, int(t["clean_findings"].sum()))
            for pack in PACKS
            for t in [rows[rows["pack"] == pack]]
        ]
    )


def markdown(table: pd.DataFrame) -> str:
    cols = list(table.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in table.itertuples(index=False):
        cells_ = [f"{v:.3f}" if isinstance(v, float) else str(v) for v in row]
        lines.append("| " + " | ".join("n/a" if c == "nan" else c for c in cells_) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", choices=tuple(SEEDS), default="matrix")
    ap.add_argument("--cells", default="", help="comma-separated cell names (default: all)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / ".cache" / "robustness")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--config", type=Path, help="audit config file")
    args = ap.parse_args()
    seeds = SEEDS[args.set]
    chosen = cells() if args.set not in RANDOMIZED else {"randomized": []}
    if args.cells:
        wanted = args.cells.split(",")
        chosen = {k: v for k, v in chosen.items() if k in wanted}
    rows: list[dict[str, object]] = []
    for name, extra in chosen.items():
        folder = args.out / args.set / name.replace("=", "-")
        folder.mkdir(parents=True, exist_ok=True)
        logs = logs_of(extra, seeds, args.set in RANDOMIZED, OBSTACLE_EXTRA.get(args.set, []))
        with ThreadPoolExecutor(args.jobs) as pool:
            runs = [pool.submit(simulate, folder, log, log_args) for log, log_args in logs.items()]
            bags = [b for b in (r.result() for r in runs) if b]
        table = evaluate(folder, bags, args.config)
        if table is None:
            continue
        rows += cell_rows(name, table)
        for r in rows[-2:]:
            print(
                f"{name:28s} {r['pack']:13s} P={r['precision']:.3f} R={r['recall']:.3f} "
                f"tp={r['tp']} fp={r['fp']} fn={r['fn']} ev={r['errors_evidence']}/{r['errors']} "
                f"clean={r['clean_findings']}",
                flush=True,
            )
    table = pd.DataFrame(rows)
    table = pd.concat([table, pooled(table)], ignore_index=True)
    report = args.out / args.set / "robustness.md"
    report.write_text(markdown(table))
    table.to_csv(args.out / args.set / "robustness.csv", index=False)
    print(f"\n{markdown(table)}\ntables: {report}")


if __name__ == "__main__":
    main()
