"""Traffic simulation (SUMO) that writes driving logs following the log contract.

from audit.sim import SimConfig, simulate
paths = simulate(SimConfig(scenario="intersection", vehicles=100, duration_s=60,
                           out=Path("town.bag"), container="both"))
"""

from __future__ import annotations

from audit.sim.config import (
    CONTAINERS,
    NETWORKS,
    OBSTACLES,
    SCENARIOS,
    WEATHERS,
    SimConfig,
    manifest_path,
)
from audit.sim.run import simulate

__all__ = [
    "CONTAINERS",
    "NETWORKS",
    "OBSTACLES",
    "SCENARIOS",
    "WEATHERS",
    "SimConfig",
    "manifest_path",
    "simulate",
]
