"""Time a 60 s / 100-vehicle intersection scenario: total, per simulated second, bag size.

    python bench/bench_simulate.py [--format bag|mcap|both] [--weather clear]
Target: under 60 s for the whole run (SUMO, camera, writing).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from audit.sim import SimConfig, simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--format", default="bag")
    ap.add_argument("--weather", default="clear")
    ap.add_argument("--vehicles", type=int, default=100)
    ap.add_argument("--duration", type=float, default=60.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cfg = SimConfig(
            scenario="intersection",
            vehicles=args.vehicles,
            duration_s=args.duration,
            seed=1,
            weather=args.weather,
            out=Path(tmp) / "bench.bag",
            container=args.format,
        )
        t0 = time.perf_counter()
        paths = simulate(cfg)
        total_s = time.perf_counter() - t0
        for p in paths:
            print(f"{p.name}: {p.stat().st_size / 2**20:.2f} MiB")
    print(
        f"total {total_s:.1f} s for {args.duration:.0f} s simulated, {args.vehicles} vehicles "
        f"({total_s / args.duration:.3f} s per simulated second, target < 60 s total)"
    )


if __name__ == "__main__":
    main()
