"""Incident-level evaluation on a held-out set of simulated logs, larger than the sample bags.

    python bench/eval_heldout.py [--out bench/.cache/heldout] [--jobs 2]

Simulates (once, cached) towns of two networks and densities in clear weather and rain, stopped-
vehicle and animal obstacles on other seeds, and clean logs, then runs `audit eval` over all of
them and prints the per-bag table and the totals per rule pack. Seeds differ from the sample bags
(11 to 16) and from the perception training bags (301 to 305).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# name -> `audit simulate` arguments
LOGS: dict[str, list[str]] = {
    "h_grid_100": ["--scenario", "intersection", "--network", "grid", "--vehicles", "100",
                   "--duration", "180", "--seed", "501"],
    "h_spider_200": ["--scenario", "intersection", "--network", "spider", "--vehicles", "200",
                     "--duration", "180", "--seed", "502"],
    "h_grid_200_rain": ["--scenario", "intersection", "--network", "grid", "--vehicles", "200",
                        "--duration", "180", "--seed", "503", "--weather", "rain"],
    "h_obstacle_vehicle_a": ["--scenario", "obstacle", "--obstacle", "vehicle", "--vehicles",
                             "100", "--duration", "60", "--seed", "504"],
    "h_obstacle_vehicle_b": ["--scenario", "obstacle", "--obstacle", "vehicle", "--vehicles",
                             "150", "--duration", "60", "--seed", "505"],
    "h_obstacle_animal_a": ["--scenario", "obstacle", "--obstacle", "animal", "--vehicles",
                            "100", "--duration", "60", "--seed", "506"],
    "h_obstacle_animal_b": ["--scenario", "obstacle", "--obstacle", "animal", "--vehicles",
                            "150", "--duration", "60", "--seed", "507"],
    "h_mixed": ["--scenario", "mixed", "--vehicles", "120", "--duration", "120", "--seed", "508"],
    "h_clean_spider": ["--scenario", "intersection", "--network", "spider", "--vehicles", "150",
                       "--duration", "120", "--seed", "509", "--flip-rate", "0"],
    "h_clean_obstacle": ["--scenario", "obstacle", "--obstacle", "vehicle", "--vehicles", "100",
                         "--duration", "60", "--seed", "510", "--keep-obstacle-label",
                         "--flip-rate", "0"],
}  # fmt: skip


def audit_cmd() -> list[str]:
    return [sys.executable, "-m", "audit"]


def simulate(out: Path, name: str, extra: list[str]) -> Path:
    path = out / f"{name}.bag"
    if not path.exists():
        cmd = [*audit_cmd(), "simulate", *extra, "--out", str(path), "--quiet"]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / ".cache" / "heldout")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--config", type=Path, help="audit config file")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(args.jobs) as pool:
        bags = list(pool.map(lambda kv: simulate(args.out, *kv), LOGS.items()))
    cmd = [*audit_cmd(), "eval", *map(str, bags), "--out", str(args.out / "eval"), "--quiet"]
    if args.config:
        cmd += ["--config", str(args.config)]
    subprocess.run(cmd, check=True)
    print(f"\ntables: {args.out / 'eval' / 'eval.md'}")


if __name__ == "__main__":
    main()
