"""Uncertainty-invoked reasoning under camera noise (the paper's setting) on six held-out logs.

    python bench/eval_noise.py [--out bench/.cache/noise] [--setup calibrated]

Simulates (once, cached) six clear-weather logs under Gaussian camera noise (`--weather
noise`): the grid network, seeds 12 to 14 (60 s, 100 vehicles) and the spider network, seeds
31 to 33 (90 s, 150 vehicles; none of these networks and seeds is among the training bags 301
to 305), then runs one `audit eval --perception` over all six with the invocation setup of
bench/eval_weather.py and prints its tables, the rows `(all)` pooled over the six logs.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from eval_weather import SETUPS

ROOT = Path(__file__).resolve().parents[1]
GRID = ["--network", "grid", "--vehicles", "100", "--duration", "60"]
SPIDER = ["--network", "spider", "--vehicles", "150", "--duration", "90"]
LOGS: dict[str, list[str]] = {
    **{f"grid{s}_noise": [*GRID, "--seed", str(s)] for s in (12, 13, 14)},
    **{f"spider{s}_noise": [*SPIDER, "--seed", str(s)] for s in (31, 32, 33)},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / ".cache" / "noise")
    ap.add_argument("--setup", default="calibrated", choices=SETUPS)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    audit = [sys.executable, "-m", "audit"]
    bags = []
    for name, extra in LOGS.items():
        path = args.out / f"{name}.bag"
        if not path.exists():
            cmd = [*audit, "simulate", "--scenario", "intersection", *extra, "--weather", "noise"]
            subprocess.run([*cmd, "--out", str(path), "--quiet"], check=True)
        bags.append(path)
    config = args.out / f"{args.setup}.toml"
    config.write_text("[invoke]\n" + SETUPS[args.setup], encoding="utf-8")
    out = args.out / f"eval_{args.setup}"
    cmd = [*audit, "eval", *map(str, bags), "--perception", "--config", str(config)]
    subprocess.run([*cmd, "--out", str(out), "--quiet"], check=True)
    print(f"\ntables: {out / 'eval_frames.md'}")


if __name__ == "__main__":
    main()
