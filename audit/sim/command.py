"""`audit simulate`: write a simulated driving log (SUMO) with injected label errors."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from audit.cli import command
from audit.errors import SimulationError
from audit.sim.config import CONTAINERS, OBSTACLES, SCENARIOS, WEATHERS, SimConfig
from audit.sim.run import simulate

EPILOG = """\
examples:
  audit simulate --scenario intersection --vehicles 100 --duration 60 --out town.bag
  audit simulate --scenario intersection --network spider --vehicles 200 --weather rain \\
      --format both --out spider_rain.bag
  audit simulate --scenario obstacle --obstacle animal --format mcap --out deer.mcap
  audit simulate --scenario intersection --flip-rate 0 --duration 25 --out clean.bag

Writes the bag(s) and <name>.manifest.csv (one row per injected label error) beside them.
Topics and types follow docs/log-contract.md; details in docs/simulate.md.
"""


def setup(p: argparse.ArgumentParser) -> None:
    p.epilog = EPILOG
    p.add_argument("--scenario", default="intersection", help=f"one of: {', '.join(SCENARIOS)}")
    p.add_argument(
        "--network",
        default="grid",
        help="grid, spider, random, or a path to a SUMO .net.xml (default: grid)",
    )
    p.add_argument("--vehicles", type=int, default=100, help="background vehicles (default 100)")
    p.add_argument("--duration", type=float, default=60.0, help="seconds of log (default 60)")
    p.add_argument("--seed", type=int, default=1, help="random seed: same seed, same bag")
    p.add_argument("--weather", default="clear", help=f"one of: {', '.join(WEATHERS)}")
    p.add_argument(
        "--flip-rate",
        type=float,
        default=4.0,
        help="injected traffic-light label flips per minute (0: clean labels; default 4)",
    )
    p.add_argument(
        "--evidence-fraction",
        type=float,
        default=0.7,
        help="share of flips placed where behaviour contradicts them (default 0.7)",
    )
    p.add_argument("--obstacle", default="vehicle", help=f"obstacle kind: {', '.join(OBSTACLES)}")
    p.add_argument(
        "--keep-obstacle-label",
        action="store_true",
        help="do not leave the obstacle out of /labels/objects",
    )
    p.add_argument(
        "--format", default="bag", help=f"container: {', '.join(CONTAINERS)} (default bag)"
    )
    p.add_argument("--out", type=Path, default=Path("sim.bag"), help="output bag path")
    p.add_argument("--image-size", default="256x192", help="camera WIDTHxHEIGHT (default 256x192)")
    p.add_argument("--no-camera", action="store_true", help="skip the camera topic")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def _size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    if not sep or not w.isdigit() or not h.isdigit():
        raise SimulationError(f"--image-size {text!r}: expected WIDTHxHEIGHT, e.g. 256x192")
    return int(w), int(h)


@command("simulate", "Simulate a driving log with SUMO (bag/mcap + error manifest).", setup)
def run(args: argparse.Namespace) -> int:
    width, height = _size(args.image_size)
    cfg = SimConfig(
        scenario=args.scenario,
        network=args.network,
        vehicles=args.vehicles,
        duration_s=args.duration,
        seed=args.seed,
        weather=args.weather,
        flip_rate_per_min=args.flip_rate,
        evidence_fraction=args.evidence_fraction,
        obstacle=args.obstacle,
        obstacle_missing=not args.keep_obstacle_label,
        out=args.out,
        container=args.format,
        image_width=width,
        image_height=height,
        camera=not args.no_camera,
    )

    def progress(msg: str) -> None:
        print(f"simulate: {msg}", file=sys.stderr)

    paths = simulate(cfg, None if args.quiet else progress)
    for path in paths:
        print(path)
    return 0
