"""What a simulation run is asked to do: one frozen dataclass and its closed vocabularies."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

from audit.errors import SimulationError


class Scenario(StrEnum):
    INTERSECTION = "intersection"  # a signalised town; the ego crosses several lights
    OBSTACLE = "obstacle"  # a blocked lane mid-block on a long multi-lane road
    MIXED = "mixed"  # a signalised town with a blocked lane too


class Weather(StrEnum):
    CLEAR = "clear"
    RAIN = "rain"
    FOG = "fog"
    NIGHT = "night"
    NOISE = "noise"  # clear weather, strong camera sensor noise (the paper's noise setting)


class NetworkKind(StrEnum):
    GRID = "grid"
    SPIDER = "spider"
    RANDOM = "random"


class ObstacleKind(StrEnum):
    VEHICLE = "vehicle"  # a stopped car (classification CAR)
    ANIMAL = "animal"  # an animal-sized object (classification UNKNOWN_SMALL)


class Container(StrEnum):
    BAG = "bag"
    MCAP = "mcap"
    BOTH = "both"


SCENARIOS: tuple[str, ...] = tuple(s.value for s in Scenario)
WEATHERS: tuple[str, ...] = tuple(w.value for w in Weather)
NETWORKS: tuple[str, ...] = tuple(n.value for n in NetworkKind)
OBSTACLES: tuple[str, ...] = tuple(o.value for o in ObstacleKind)
CONTAINERS: tuple[str, ...] = tuple(c.value for c in Container)


@dataclass(frozen=True)
class SimConfig:
    """One simulated drive. `out` is the bag path; its suffix is replaced per container."""

    scenario: str = Scenario.INTERSECTION.value
    network: str = NetworkKind.GRID.value  # a NetworkKind value or a path to a .net.xml
    vehicles: int = 100  # background road users in the town (the paper used 100 and 200)
    duration_s: float = 60.0
    seed: int = 1
    weather: str = Weather.CLEAR.value
    flip_rate_per_min: float = 4.0  # injected traffic-light label flips per minute of log
    evidence_fraction: float = 0.7  # share of flips placed where behaviour contradicts them
    obstacle: str = ObstacleKind.VEHICLE.value
    obstacle_missing: bool = True  # leave the obstacle out of /labels/objects while in range
    out: Path = Path("sim.bag")
    container: str = Container.BAG.value
    image_width: int = 256
    image_height: int = 192
    jpeg_quality: int = 80
    camera: bool = True
    step_s: float = 0.1  # 10 Hz
    warmup_s: float = 15.0  # traffic runs this long before the ego starts and recording begins
    object_range_m: float = 100.0  # road users further from the ego are not published
    trigger_length_m: float = 30.0  # trigger volume: this much of each approach before the line
    compress: bool = True

    def validated(self) -> SimConfig:
        """Self, after checking every closed choice and range (SimulationError names the key)."""
        _choice("scenario", self.scenario, SCENARIOS)
        _choice("weather", self.weather, WEATHERS)
        _choice("obstacle", self.obstacle, OBSTACLES)
        _choice("container", self.container, CONTAINERS)
        if self.network not in NETWORKS and not self.network.endswith(".net.xml"):
            raise SimulationError(
                f"network {self.network!r}: expected one of {', '.join(NETWORKS)} "
                "or a path to a .net.xml file"
            )
        if self.network.endswith(".net.xml") and not Path(self.network).is_file():
            raise SimulationError(f"network {self.network}: file not found")
        if self.vehicles < 0:
            raise SimulationError(f"vehicles: must be >= 0, got {self.vehicles}")
        if not 0 <= self.seed < 2**31:  # SUMO's --seed and numpy's generator take these
            raise SimulationError(f"seed: must be within 0..{2**31 - 1}, got {self.seed}")
        if not 1.0 <= self.duration_s <= 3600.0:
            raise SimulationError(f"duration_s: must be within 1..3600 s, got {self.duration_s}")
        if self.flip_rate_per_min < 0:
            raise SimulationError(f"flip_rate_per_min: must be >= 0, got {self.flip_rate_per_min}")
        if not 0.0 <= self.evidence_fraction <= 1.0:
            raise SimulationError(
                f"evidence_fraction: must be within 0..1, got {self.evidence_fraction}"
            )
        if not (32 <= self.image_width <= 2048 and 32 <= self.image_height <= 2048):
            raise SimulationError(
                f"image size {self.image_width}x{self.image_height}: each side must be 32..2048"
            )
        return self

    @property
    def n_frames(self) -> int:
        return round(self.duration_s / self.step_s)

    def out_paths(self) -> list[Path]:
        """The bag files this run writes (one per container)."""
        # append rather than with_suffix: a dotted name ("town.v2") keeps its inner dots
        base = self.out.with_suffix("")
        exts = ("bag", "mcap") if self.container == Container.BOTH else (self.container,)
        return [base.with_name(f"{base.name}.{ext}") for ext in exts]


def _choice(key: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise SimulationError(f"unknown {key} {value!r}; choose one of: {', '.join(allowed)}")


def manifest_path(bag: Path) -> Path:
    """`<bag name>.manifest.csv` beside the bag: the name without the container suffix, so a
    `.bag` and an `.mcap` of the same run share one manifest (their frames are identical)."""
    return bag.with_name(f"{bag.stem}.manifest.csv")
