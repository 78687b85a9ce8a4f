"""`audit simulate`: write a simulated driving log (SUMO) with injected label errors."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from audit.cli.registry import command
from audit.cli.terminal import for_terminal
from audit.errors import SimulationError
from audit.sim.config import (
    CONTAINERS,
    DRIVER_MODELS,
    EGO_STYLES,
    LAYOUTS,
    MIX_PRESETS,
    OBSTACLES,
    RATES_HZ,
    SCENARIOS,
    TRACKER_PRESETS,
    WEATHERS,
    SimConfig,
    tracker_noise_from_text,
)
from audit.sim.run import simulate

EPILOG = """\
examples:
  audit simulate --scenario intersection --vehicles 100 --duration 60 --out town.bag
  audit simulate --scenario intersection --network spider --vehicles 200 --weather rain \\
      --format both --out spider_rain.bag
  audit simulate --scenario obstacle --obstacle animal --format mcap --out deer.mcap
  audit simulate --scenario intersection --flip-rate 0 --duration 25 --out clean.bag
  audit simulate --light-layout carla --vehicle-mix varied --driver-model mixed \\
      --ego-style assertive --tracker-noise tracker --rate-hz 20 --out carla_like.bag
  audit simulate --randomize --seed 7 --out world7.bag   # every world axis drawn from the seed

Writes the bag(s), <name>.manifest.csv (one row per injected label error),
<name>.behaviours.csv (behaviour ground truth) and <name>.world.json (every resolved world
setting) beside them. Without the world options the log is the one of earlier versions.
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
        "--obstacle-flow",
        type=float,
        default=0.0,
        help="extra road users per minute entering the obstacle's road at its start, 0..120 "
        "(default 0: the town's own traffic only)",
    )
    p.add_argument(
        "--format", default="bag", help=f"container: {', '.join(CONTAINERS)} (default bag)"
    )
    p.add_argument("--out", type=Path, default=Path("sim.bag"), help="output bag path")
    p.add_argument("--image-size", default="256x192", help="camera WIDTHxHEIGHT (default 256x192)")
    p.add_argument("--no-camera", action="store_true", help="skip the camera topic")
    p.add_argument(
        "--surround",
        action="store_true",
        help="add the six surround cameras (-120..180 deg, 90 deg FOV, 128x96), their "
        "CameraInfo, /tf_static and the bird's-eye truth /ground_truth/bev",
    )
    w = p.add_argument_group("world (defaults reproduce earlier logs; docs/simulate.md)")
    w.add_argument(
        "--light-layout",
        default="lane_box",
        help=f"{', '.join(LAYOUTS)}: lane_box = head across the junction, trigger box over the "
        "approach; carla = head at the near kerb, thin box before the line; none = zero-size "
        "volumes (default lane_box)",
    )
    w.add_argument(
        "--trigger-depth",
        type=float,
        default=None,
        help="trigger volume depth along the lane, 2..50 m (default: 30 lane_box, 3 carla)",
    )
    w.add_argument(
        "--claim-range",
        type=float,
        default=None,
        help="light claims hold within this many m of the stop line, 5..300 "
        "(default: inside the volume for lane_box, 60 for carla/none)",
    )
    w.add_argument(
        "--head-past-line",
        type=float,
        default=None,
        help="light head this many m past the stop line, 0..40 (default 14 lane_box, 2 carla)",
    )
    w.add_argument(
        "--vehicle-mix",
        default="default",
        help=f"{' or '.join(MIX_PRESETS)} or shares like car=0.6,van=0.2,truck=0.1,bus=0.1 "
        "(default: 85%% cars, 15%% trucks of fixed size)",
    )
    w.add_argument(
        "--driver-model",
        default="default",
        help=f"background drivers: {', '.join(DRIVER_MODELS)} (default: SUMO's own)",
    )
    w.add_argument(
        "--ego-style", default="default", help=f"ego driving style: {', '.join(EGO_STYLES)}"
    )
    w.add_argument(
        "--light-cycle", type=float, default=None, help="light cycle, 20..180 s (default 50)"
    )
    w.add_argument("--yellow", type=float, default=None, help="yellow duration, 1..6 s (default 3)")
    w.add_argument(
        "--tracker-noise",
        default="clean",
        help=f"/carla/objects noise: {', '.join(TRACKER_PRESETS)}, optionally with overrides "
        "such as tracker,pos_std_m=0.5,latency_frames=2 (default clean)",
    )
    w.add_argument(
        "--rate-hz",
        type=int,
        default=10,
        help=f"recording rate: {' or '.join(str(r) for r in RATES_HZ)} Hz (default 10)",
    )
    w.add_argument(
        "--randomize",
        action="store_true",
        help="draw every world option above from --seed (recorded in <name>.world.json)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def _size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    if not sep or not w.isdigit() or not h.isdigit():
        raise SimulationError(f"--image-size {text!r}: expected WIDTHxHEIGHT, e.g. 256x192")
    return int(w), int(h)


def _step(rate_hz: int) -> float:
    if rate_hz not in RATES_HZ:
        raise SimulationError(
            f"--rate-hz {rate_hz}: choose {' or '.join(str(r) for r in RATES_HZ)}"
        )
    return 0.1 if rate_hz == 10 else 1.0 / rate_hz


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
        obstacle_flow_per_min=args.obstacle_flow,
        out=args.out,
        container=args.format,
        image_width=width,
        image_height=height,
        camera=not args.no_camera,
        light_layout=args.light_layout,
        trigger_length_m=args.trigger_depth,
        claim_range_m=args.claim_range,
        head_past_line_m=args.head_past_line,
        vehicle_mix=args.vehicle_mix,
        driver_model=args.driver_model,
        ego_style=args.ego_style,
        light_cycle_s=args.light_cycle,
        yellow_s=args.yellow,
        tracker_noise=tracker_noise_from_text(args.tracker_noise),
        step_s=_step(args.rate_hz),
        randomize=args.randomize,
        surround=args.surround,
    )

    def progress(msg: str) -> None:
        print(for_terminal(f"simulate: {msg}"), file=sys.stderr)

    paths = simulate(cfg, None if args.quiet else progress)
    for path in paths:
        print(for_terminal(path))
    return 0
