"""Frame-level evaluation in bad weather: the paper's Tables 1 and 3 on held-out towns.

    python bench/eval_weather.py [--out bench/.cache/weather] [--setups dynamic calibrated]

Simulates (once, cached) two held-out towns (grid seed 12, 60 s, 100 vehicles; spider seed 31,
90 s, 150 vehicles; neither network nor seed is among the training bags 301 to 305) in clear
weather, rain, fog, night and under camera noise (`--weather noise`, the paper's setting for its
uncertainty experiment), then runs `audit eval --perception` over the ten logs once per
invocation setup and prints its three tables (per system, F1 gain kept, uncertainty on wrong
and right frames). Each setup's files land in <out>/eval_<setup>/.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WEATHERS = ("clear", "rain", "fog", "night", "noise")
TOWNS: dict[str, list[str]] = {
    "grid12": ["--scenario", "intersection", "--network", "grid", "--vehicles", "100",
               "--duration", "60", "--seed", "12"],
    "spider31": ["--scenario", "intersection", "--network", "spider", "--vehicles", "150",
                 "--duration", "90", "--seed", "31"],
}  # fmt: skip

# setup name -> [invoke] table of the config it runs with
SETUPS: dict[str, str] = {
    "dynamic": 'mode = "uncertainty"\nthreshold = "dynamic"\n',
    "dynamic_spread": 'mode = "uncertainty"\nthreshold = "dynamic"\nspread_s = 0.5\n',
    "calibrated": 'mode = "uncertainty"\nthreshold = "calibrated"\ncalibrated_quantile = 0.95\n',
    "calibrated_distance": (
        'mode = "uncertainty"\nthreshold = "calibrated"\ncalibrated_quantile = 0.95\n'
        'uncertainty = "distance"\n'
    ),
    "calibrated_epistemic": (
        'mode = "uncertainty"\nthreshold = "calibrated"\ncalibrated_quantile = 0.95\n'
        'uncertainty = "epistemic"\n'
    ),
    "calibrated_temporal": (
        'mode = "uncertainty"\nthreshold = "calibrated"\ncalibrated_quantile = 0.95\n'
        'uncertainty = "temporal"\n'
    ),
    # chosen on twelve dev noise logs (docs/evaluation.md): the smallest share of frames
    # among the setups that kept at least 95 % of the gain there
    "temporal_not_red": (
        'mode = "uncertainty"\nthreshold = "calibrated"\ncalibrated_quantile = 0.90\n'
        'uncertainty = "temporal"\nclaims = "not_red"\n'
    ),
}


def simulate(out: Path) -> list[Path]:
    paths = []
    for town, args in TOWNS.items():
        for weather in WEATHERS:
            path = out / f"{town}_{weather}.bag"
            if not path.exists():
                cmd = [sys.executable, "-m", "audit", "simulate", *args, "--weather", weather]
                subprocess.run([*cmd, "--out", str(path), "--quiet"], check=True)
            paths.append(path)
    return paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / ".cache" / "weather")
    ap.add_argument("--setups", nargs="+", default=["dynamic", "calibrated"], choices=SETUPS)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    bags = simulate(args.out)
    for setup in args.setups:
        config = args.out / f"{setup}.toml"
        config.write_text("[invoke]\n" + SETUPS[setup])
        dest = args.out / f"eval_{setup}"
        cmd = [sys.executable, "-m", "audit", "eval", *map(str, bags), "--perception"]
        cmd += ["--config", str(config), "--out", str(dest), "--quiet"]
        print(f"## {setup}\n\n[invoke]\n{SETUPS[setup]}", flush=True)
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        print((dest / "eval_frames.md").read_text(), flush=True)


if __name__ == "__main__":
    main()
