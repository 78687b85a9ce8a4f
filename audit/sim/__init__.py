"""Traffic simulation (SUMO) that writes driving logs following the log contract.

from audit.sim import SimConfig, simulate
paths = simulate(SimConfig(scenario="intersection", vehicles=100, duration_s=60,
                           out=Path("town.bag"), container="both"))
"""

from __future__ import annotations

from audit.sim.config import (
    CONTAINERS,
    DRIVER_MODELS,
    EGO_STYLES,
    LAYOUTS,
    NETWORKS,
    OBSTACLES,
    SCENARIOS,
    TRACKER_PRESETS,
    WEATHERS,
    SimConfig,
    TrackerNoise,
    manifest_path,
)
from audit.sim.run import simulate
from audit.sim.variety import world_path

__all__ = [
    "CONTAINERS",
    "DRIVER_MODELS",
    "EGO_STYLES",
    "LAYOUTS",
    "NETWORKS",
    "OBSTACLES",
    "SCENARIOS",
    "TRACKER_PRESETS",
    "WEATHERS",
    "SimConfig",
    "TrackerNoise",
    "manifest_path",
    "simulate",
    "world_path",
]
