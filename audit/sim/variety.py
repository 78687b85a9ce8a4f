"""Worlds unlike our own: `--randomize` draws every world axis from the seed, and every log's
resolved world is recorded in `<stem>.world.json` beside its manifest.

The draws use their own generator (`np.random.default_rng([seed, 13])`), so the world's
traffic draws are those of the same seed without `--randomize`.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from audit.atomic import write_text_atomic
from audit.errors import SimulationError
from audit.sim.config import (
    DRIVER_MODELS,
    EGO_STYLES,
    RATES_HZ,
    LightLayout,
    SimConfig,
    TrackerNoise,
    parse_mix,
)
from audit.sim.fleet import DRIVER_RANGES, VEHICLE_CLASSES, VehicleSpec, fleet_summary
from audit.sim.fleet import EGO_STYLES as EGO_STYLE_ATTRS

WORLD_AXES: tuple[str, ...] = (
    "light_layout",
    "trigger_length_m",
    "claim_range_m",
    "head_past_line_m",
    "vehicle_mix",
    "driver_model",
    "ego_style",
    "light_cycle_s",
    "yellow_s",
    "tracker_noise",
    "step_s",
    "obstacle_flow_per_min",
)


def randomized(cfg: SimConfig) -> SimConfig:
    """`cfg` with every world axis drawn from its seed (unchanged without `randomize`)."""
    if not cfg.randomize:
        return cfg
    rng = np.random.default_rng([cfg.seed, 13])
    layout = str(rng.choice([x.value for x in LightLayout], p=[0.4, 0.4, 0.2]))
    depth: float | None = None
    if layout == LightLayout.LANE_BOX:
        depth = _u(rng, 2.0, 50.0)
        head = _u(rng, 8.0, 20.0)
    elif layout == LightLayout.CARLA:
        depth = _u(rng, 2.0, 4.0)
        head = _u(rng, 1.0, 3.0)
    else:
        head = _u(rng, 1.0, 20.0)
    claim: float | None = _u(rng, 30.0, 100.0)
    if layout == LightLayout.LANE_BOX and rng.random() < 0.5:
        claim = None  # inside the volume, as the default world
    car = rng.uniform(0.4, 0.9)
    others = rng.dirichlet([1.0, 1.0, 1.0]) * (1.0 - car)
    mix = ",".join(f"{name}={share:.3f}" for name, share in zip(VEHICLE_CLASSES, [car, *others]))
    noise = TrackerNoise()
    if rng.random() < 0.5:
        noise = TrackerNoise(
            pos_std_m=_u(rng, 0.1, 0.5),
            heading_std_deg=_u(rng, 1.0, 5.0),
            speed_std_mps=_u(rng, 0.1, 0.5),
            drop_prob=_u(rng, 0.0, 0.05),
            false_track_rate_hz=_u(rng, 0.0, 1.0),
            false_track_frames=int(rng.integers(2, 9)),
            id_switch_prob=round(float(rng.uniform(0.0, 0.003)), 4),
            latency_frames=int(rng.integers(0, 3)),
        )
    rate = int(rng.choice(RATES_HZ))
    # drawn last, so the draws above stay those of logs randomized before it was added
    flow = _u(rng, 0.0, 24.0)
    return dataclasses.replace(
        cfg,
        light_layout=layout,
        trigger_length_m=depth,
        claim_range_m=claim,
        head_past_line_m=head,
        vehicle_mix=mix,
        driver_model=str(rng.choice(DRIVER_MODELS)),
        ego_style=str(rng.choice(EGO_STYLES)),
        light_cycle_s=float(round(rng.uniform(30.0, 90.0))),
        yellow_s=round(float(rng.uniform(2.0, 4.0)) * 2) / 2,
        tracker_noise=noise,
        step_s=1.0 / rate,
        obstacle_flow_per_min=flow,
    )


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return round(float(rng.uniform(lo, hi)), 2)


def world_path(bag: Path) -> Path:
    """`<bag name>.world.json` beside the bag (shared by its .bag and .mcap)."""
    return bag.with_name(f"{bag.stem}.world.json")


def world_record(cfg: SimConfig, fleet: list[VehicleSpec]) -> dict[str, Any]:
    """Every setting of the run, world axes resolved to what was simulated."""
    out: dict[str, Any] = {
        f.name: getattr(cfg, f.name)
        for f in dataclasses.fields(cfg)
        if f.name not in ("out", "tracker_noise")
    }
    out["network"] = str(cfg.network)
    out["tracker_noise"] = dataclasses.asdict(cfg.tracker_noise)
    out["rate_hz"] = cfg.rate_hz
    out["trigger_length_m"] = cfg.trigger_depth_m
    out["claim_range_m"] = cfg.claim_range
    out["claim_rule"] = "inside_trigger_volume" if cfg.claim_range is None else "range"
    out["head_past_line_m"] = cfg.head_offset_m
    out["vehicle_shares"] = parse_mix(cfg.vehicle_mix)
    out["vehicle_classes"] = {
        name: {
            "classification": vc.classification,
            "length_m": list(vc.length_m),
            "width_m": list(vc.width_m),
            "height_m": list(vc.height_m),
        }
        for name, vc in VEHICLE_CLASSES.items()
    }
    out["fleet"] = fleet_summary(fleet) if fleet else {"fixed": "car 4.5x1.8 m, truck 8x2.4 m"}
    out["driver_ranges"] = (
        {k: list(v) for k, v in DRIVER_RANGES.items()} if cfg.driver_model != "default" else {}
    )
    out["ego_style_params"] = EGO_STYLE_ATTRS.get(cfg.ego_style, {})
    rounded: dict[str, Any] = _rounded(out)
    return rounded


def _rounded(value: Any) -> Any:
    if isinstance(value, float):
        return round(value, 4)
    if isinstance(value, dict):
        return {str(k): _rounded(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_rounded(v) for v in value]
    return value


def write_world(path: Path, cfg: SimConfig, fleet: list[VehicleSpec]) -> Path:
    """The world record as sorted JSON; written to a temporary name, then renamed."""
    text = json.dumps(world_record(cfg, fleet), sort_keys=True, indent=2) + "\n"
    try:
        write_text_atomic(path, text)
    except OSError as err:
        raise SimulationError(f"{path}: cannot write ({err})") from err
    return path
