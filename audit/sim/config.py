"""What a simulation run is asked to do: one frozen dataclass and its closed vocabularies."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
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


class LightLayout(StrEnum):
    LANE_BOX = "lane_box"  # head across the junction; box over the last metres of the approach
    CARLA = "carla"  # head at the near kerb past the line; a thin box across the lanes
    NONE = "none"  # lights listed with a zero-size trigger volume


class DriverModel(StrEnum):
    DEFAULT = "default"  # SUMO's default driver for every background vehicle (as before)
    KRAUSS = "krauss"  # Krauss, per-vehicle decel, tau, sigma and lane-change parameters
    IDM = "idm"  # the Intelligent Driver Model, per-vehicle parameters as krauss
    MIXED = "mixed"  # each vehicle Krauss or IDM (even odds)


class EgoStyle(StrEnum):
    DEFAULT = "default"
    CAUTIOUS = "cautious"  # gentle, long headway, below the limit
    ASSERTIVE = "assertive"  # brisk, short headway, above the limit, drives on yellow / early red


SCENARIOS: tuple[str, ...] = tuple(s.value for s in Scenario)
WEATHERS: tuple[str, ...] = tuple(w.value for w in Weather)
NETWORKS: tuple[str, ...] = tuple(n.value for n in NetworkKind)
OBSTACLES: tuple[str, ...] = tuple(o.value for o in ObstacleKind)
CONTAINERS: tuple[str, ...] = tuple(c.value for c in Container)
LAYOUTS: tuple[str, ...] = tuple(x.value for x in LightLayout)
DRIVER_MODELS: tuple[str, ...] = tuple(d.value for d in DriverModel)
EGO_STYLES: tuple[str, ...] = tuple(e.value for e in EgoStyle)
RATES_HZ: tuple[int, ...] = (10, 20)
# per light layout: trigger depth along the lane, metres from the stop line to the head, and the
# claim range (None: the claim streams hold a light exactly inside its trigger volume)
LAYOUT_DEFAULTS: dict[str, tuple[float, float, float | None]] = {
    LightLayout.LANE_BOX: (30.0, 14.0, None),
    LightLayout.CARLA: (3.0, 2.0, 60.0),
    LightLayout.NONE: (0.0, 14.0, 60.0),
}
TRIGGER_DEPTH_RANGE_M = (2.0, 50.0)
CLAIM_RANGE_M = (5.0, 300.0)
HEAD_PAST_RANGE_M = (0.0, 40.0)
CYCLE_RANGE_S = (20.0, 180.0)
YELLOW_RANGE_S = (1.0, 6.0)


@dataclass(frozen=True)
class TrackerNoise:
    """How a tracker's object list differs from the truth (on /carla/objects only)."""

    pos_std_m: float = 0.0  # Gaussian jitter of the box centre, per axis
    heading_std_deg: float = 0.0
    speed_std_mps: float = 0.0
    drop_prob: float = 0.0  # per object and frame: the detection is missing
    false_track_rate_hz: float = 0.0  # new short false tracks per second of log
    false_track_frames: int = 5  # a false track lives 2..this many frames
    id_switch_prob: float = 0.0  # per object and frame: its id changes from then on
    latency_frames: int = 0  # the list shows the state of this many frames ago

    @property
    def clean(self) -> bool:
        return self == TrackerNoise()

    def validated(self) -> TrackerNoise:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, int | float) or value < 0 or value != value:
                raise SimulationError(f"tracker_noise.{f.name}: must be >= 0, got {value!r}")
        for key in ("drop_prob", "id_switch_prob"):
            if getattr(self, key) > 0.5:
                raise SimulationError(f"tracker_noise.{key}: must be within 0..0.5")
        if not 2 <= self.false_track_frames <= 100:
            raise SimulationError("tracker_noise.false_track_frames: must be within 2..100")
        if self.latency_frames > 10 or self.latency_frames != int(self.latency_frames):
            raise SimulationError("tracker_noise.latency_frames: must be an integer 0..10")
        if self.pos_std_m > 5 or self.heading_std_deg > 45 or self.speed_std_mps > 5:
            raise SimulationError("tracker_noise: jitter must be <= 5 m, 45 deg, 5 m/s")
        if self.false_track_rate_hz > 20:
            raise SimulationError("tracker_noise.false_track_rate_hz: must be within 0..20")
        return self


VEHICLE_CLASSES: tuple[str, ...] = ("car", "van", "truck", "bus")
# "default" keeps the two fixed-size types of old; any other mix draws sizes per vehicle
MIX_PRESETS: dict[str, str] = {
    "default": "car=0.85,truck=0.15",
    "varied": "car=0.6,van=0.15,truck=0.15,bus=0.1",
}


def parse_mix(text: str) -> dict[str, float]:
    """A vehicle mix (preset name or `class=share,...`) -> normalised shares per class."""
    spec = MIX_PRESETS.get(text, text)
    shares: dict[str, float] = {}
    for item in spec.split(","):
        name, sep, value = item.strip().partition("=")
        if not sep or name not in VEHICLE_CLASSES or name in shares:
            raise SimulationError(
                f"vehicle_mix {text!r}: expected {' or '.join(MIX_PRESETS)} or shares like "
                f"car=0.7,van=0.1,truck=0.1,bus=0.1 (classes: {', '.join(VEHICLE_CLASSES)})"
            )
        try:
            shares[name] = float(value)
        except ValueError as err:
            raise SimulationError(f"vehicle_mix {text!r}: {name} share not a number") from err
        if not 0.0 <= shares[name] <= 1e6:
            raise SimulationError(f"vehicle_mix {text!r}: {name} share must be >= 0")
    total = sum(shares.values())
    if total <= 0:
        raise SimulationError(f"vehicle_mix {text!r}: the shares sum to zero")
    return {k: v / total for k, v in shares.items()}


TRACKER_PRESETS: dict[str, TrackerNoise] = {
    "clean": TrackerNoise(),
    "tracker": TrackerNoise(
        pos_std_m=0.3,
        heading_std_deg=3.0,
        speed_std_mps=0.3,
        drop_prob=0.03,
        false_track_rate_hz=0.5,
        false_track_frames=6,
        id_switch_prob=0.001,
        latency_frames=1,
    ),
}


def tracker_noise_from_text(text: str) -> TrackerNoise:
    """`clean`, `tracker`, or a preset with overrides: `tracker,pos_std_m=0.5,latency_frames=2`."""
    name, *overrides = [part.strip() for part in text.split(",")]
    if name not in TRACKER_PRESETS:
        raise SimulationError(
            f"unknown tracker_noise {name!r}; choose one of: {', '.join(TRACKER_PRESETS)} "
            "(then optional ,key=value overrides)"
        )
    noise = TRACKER_PRESETS[name]
    known = {f.name: f.type for f in fields(TrackerNoise)}
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or key not in known:
            raise SimulationError(
                f"tracker_noise {item!r}: expected key=value with key one of: {', '.join(known)}"
            )
        try:
            number: float = int(value) if known[key] == "int" else float(value)
        except ValueError as err:
            raise SimulationError(f"tracker_noise.{key}: not a number: {value!r}") from err
        noise = replace(noise, **{key: number})  # type: ignore[arg-type]
    return noise.validated()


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
    # extra road users per minute entering the obstacle's edge at its start (0: none, the town's
    # own traffic only)
    obstacle_flow_per_min: float = 0.0
    out: Path = Path("sim.bag")
    container: str = Container.BAG.value
    image_width: int = 256
    image_height: int = 192
    jpeg_quality: int = 80
    camera: bool = True
    step_s: float = 0.1  # 10 Hz
    warmup_s: float = 15.0  # traffic runs this long before the ego starts and recording begins
    object_range_m: float = 100.0  # road users further from the ego are not published
    # trigger volume depth along the approach, ending at the stop line (None: the layout's own,
    # 30 m for lane_box, 3 m for carla, 0 for none)
    trigger_length_m: float | None = None
    compress: bool = True
    light_layout: str = LightLayout.LANE_BOX.value
    claim_range_m: float | None = None  # None: lane_box claims inside the volume, others 60 m
    head_past_line_m: float | None = None  # None: lane_box 14 m (far corner), carla 2 m
    # "default" (85 % cars 4.5x1.8 m, 15 % trucks 8x2.4 m), "varied", or shares such as
    # "car=0.6,van=0.15,truck=0.15,bus=0.1" (sizes then drawn per vehicle, docs/simulate.md)
    vehicle_mix: str = "default"
    driver_model: str = DriverModel.DEFAULT.value
    ego_style: str = EgoStyle.DEFAULT.value
    light_cycle_s: float | None = None  # None: the network's own (50 s, 40 s with obstacles)
    yellow_s: float | None = None  # None: the network's own (netgenerate: 3 s)
    tracker_noise: TrackerNoise = field(default_factory=TrackerNoise)
    randomize: bool = False  # sample every world axis from the seed (audit.sim.variety)
    # the paper's six surround cameras and the bird's-eye truth (audit.sim.surround); off
    # leaves the log byte-identical to one written before the option existed
    surround: bool = False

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
        if not 0.0 <= self.obstacle_flow_per_min <= 120.0:
            raise SimulationError(
                f"obstacle_flow_per_min: must be within 0..120, got {self.obstacle_flow_per_min}"
            )
        if not 0.0 <= self.evidence_fraction <= 1.0:
            raise SimulationError(
                f"evidence_fraction: must be within 0..1, got {self.evidence_fraction}"
            )
        if not (32 <= self.image_width <= 2048 and 32 <= self.image_height <= 2048):
            raise SimulationError(
                f"image size {self.image_width}x{self.image_height}: each side must be 32..2048"
            )
        self._validate_world()
        return self

    def _validate_world(self) -> None:
        _choice("light_layout", self.light_layout, LAYOUTS)
        _choice("driver_model", self.driver_model, DRIVER_MODELS)
        _choice("ego_style", self.ego_style, EGO_STYLES)
        if self.rate_hz not in RATES_HZ or abs(self.step_s * self.rate_hz - 1.0) > 1e-9:
            raise SimulationError(
                f"step_s: {self.step_s} s is not a supported rate; choose "
                f"{' or '.join(f'{1 / r:g} s ({r} Hz)' for r in RATES_HZ)}"
            )
        depth = self.trigger_length_m
        if self.light_layout == LightLayout.NONE and depth not in (None, 0.0):
            raise SimulationError(f"trigger_length_m: the none layout has no volume, got {depth}")
        if self.light_layout != LightLayout.NONE and depth is not None:
            _within("trigger_length_m", depth, TRIGGER_DEPTH_RANGE_M, "m")
        if self.claim_range_m is not None:
            _within("claim_range_m", self.claim_range_m, CLAIM_RANGE_M, "m")
        if self.head_past_line_m is not None:
            _within("head_past_line_m", self.head_past_line_m, HEAD_PAST_RANGE_M, "m")
        if self.light_cycle_s is not None:
            _within("light_cycle_s", self.light_cycle_s, CYCLE_RANGE_S, "s")
        if self.yellow_s is not None:
            _within("yellow_s", self.yellow_s, YELLOW_RANGE_S, "s")
        if not isinstance(self.tracker_noise, TrackerNoise):
            raise SimulationError("tracker_noise: expected an audit.sim.TrackerNoise")
        self.tracker_noise.validated()
        parse_mix(self.vehicle_mix)

    @property
    def rate_hz(self) -> int:
        return round(1.0 / self.step_s) if self.step_s > 0 else 0

    @property
    def frame_scale(self) -> int:
        """Frames per tenth of a second: frame-count constants were written for 10 Hz."""
        return max(1, round(0.1 / self.step_s))

    @property
    def trigger_depth_m(self) -> float:
        if self.light_layout == LightLayout.NONE:
            return 0.0
        if self.trigger_length_m is not None:
            return self.trigger_length_m
        return LAYOUT_DEFAULTS[self.light_layout][0]

    @property
    def head_offset_m(self) -> float:
        """Metres from the stop line to the light head, along the lane."""
        if self.head_past_line_m is not None:
            return self.head_past_line_m
        return LAYOUT_DEFAULTS[self.light_layout][1]

    @property
    def claim_range(self) -> float | None:
        """The claim streams' light range from the stop line (None: inside the volume)."""
        if self.claim_range_m is not None:
            return self.claim_range_m
        return LAYOUT_DEFAULTS[self.light_layout][2]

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


def _within(key: str, value: float, bounds: tuple[float, float], unit: str) -> None:
    lo, hi = bounds
    if not lo <= value <= hi:
        raise SimulationError(f"{key}: must be within {lo:g}..{hi:g} {unit}, got {value}")


def manifest_path(bag: Path) -> Path:
    """`<bag name>.manifest.csv` beside the bag: the name without the container suffix, so a
    `.bag` and an `.mcap` of the same run share one manifest (their frames are identical)."""
    return bag.with_name(f"{bag.stem}.manifest.csv")
