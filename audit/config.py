"""Run configuration: frozen dataclasses, loaded from TOML; unknown keys are errors.

A config file mirrors these sections (see docs/config.md)::

    [topics]            # role = "topic name"   (same as --topic ROLE=NAME)
    ego_odometry = "/vehicle/odom"

    [align]
    tolerance_ms = 60

    [signals]
    stop_speed_mps = 0.3

    [clusters]
    window_s = 20.0

    [rules.traffic_light]   # parameters of a rule pack, by name (see `audit explain RULE`)
    first_in_line_cm = 600

    [invoke]
    mode = "uncertainty"

    [report]
    min_severity = "warning"
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from audit.errors import ConfigError
from audit.ingest.tables import DEFAULT_TOPICS, Role

if TYPE_CHECKING:
    import argparse


@dataclass(frozen=True)
class AlignConfig:
    tolerance_ms: float = 60.0  # a message further than this from every frame is unmatched


@dataclass(frozen=True)
class IngestConfig:
    # What one log's audit may add to its process's resident memory, from the start of its
    # ingest to its findings (audit.ingest.budget.memory_budget); over it, that log fails
    # with one line and the run goes on. 0: no limit. The largest logs measured take 700 MB.
    max_memory_mb: int = 4096


@dataclass(frozen=True)
class SignalConfig:
    """Thresholds of the vectorised signal layer (geometry, speeds, look-ahead)."""

    stop_speed_mps: float = 0.5  # below this a vehicle stands
    go_speed_mps: float = 2.0  # above this a vehicle proceeds
    lookahead_s: float = 1.5  # a stand must last this long; a crossing must happen within it
    proceed_horizon_s: float = 4.0  # ego_proceeds: crosses the stop line within this
    stop_horizon_s: float = 6.0  # ego_stopping: comes to a stand at the line within this
    wait_dist_m: float = 60.0  # ego_waiting: stop line at most this far ahead
    # a light a claim names governs the ego up to this much travel before its junction
    approach_max_m: float = 60.0
    # road users' speeds are median-filtered over this window before "stands" is decided:
    # tracker speed noise (a few tenths of m/s) flickers around stop_speed_mps otherwise
    stand_median_s: float = 0.5
    # the hardest braking a driver is expected to use to stop for a light that turns red;
    # nearer the line than v^2 / 2a it goes on (the dilemma zone), so the red is no evidence
    max_stop_decel_mps2: float = 5.0
    # the braking a driver uses for a light without alarm (ITE's 3.0 m/s^2, 10 ft/s^2, of its
    # yellow-interval formula): an ego that could still stop at this when a red claim turned
    # green had not gone on under the red
    comfortable_decel_mps2: float = 3.0
    lane_half_width_m: float = 1.6  # lateral offset that still counts as the ego's lane
    lead_max_dist_m: float = 60.0
    cross_min_angle_deg: float = 50.0  # heading difference that makes traffic "cross"
    object_range_m: float = 100.0  # road users further from the ego are ignored
    region_ahead_m: float = 150.0  # obstacle search region ahead of a lane-change cluster
    region_margin_m: float = 6.0  # lateral margin of that region
    # --- added by the signal layer (audit/signals/) ---
    lane_change_window_s: float = 4.0  # a lane change completes within this time
    lane_change_min_m: float = 2.5  # lateral shift (about a lane, 3-3.5 m) that is a lane change
    lane_change_max_heading_deg: float = 20.0  # larger heading change in the window: a curve
    lane_change_min_travel_m: float = 5.0  # travel over the window below this: no lane change
    turn_min_angle_deg: float = 30.0  # heading change through a junction that makes a turn
    lead_max_heading_deg: float = 30.0  # a lead vehicle heads within this of the ego heading
    junction_near_m: float = 2.0  # cross traffic counts this close to the junction polygon
    blocker_past_line_m: float = 6.0  # blockers up to this far past the stop line (crosswalk)
    track_gap_s: float = 0.5  # a track missing longer than this starts a new segment
    claim_settle_s: float = 0.5  # claim_light_soon: the claim changes within this time
    claim_hold_s: float = 1.0  # ... and keeps its new state at least this long
    obstacle_hold_s: float = (
        10.0  # a lane-change cluster stays active this long after its last event
    )
    # --- obstacle: smoothed tracks and the swerve signature ---
    # Gaussian sigma of the per-segment smoothing of track x, y and heading before lane
    # changes are looked for: tracker jitter (decimetres, degrees) is far faster than a lane
    # change (seconds)
    track_smooth_s: float = 0.5
    # hysteresis of a lane change: the track held its line this long before it, and the new
    # offset of at least lane_change_min_m still holds this long after the window
    lane_change_hold_s: float = 1.0
    # ... over which a track keeps to its line while it strays less than this from it
    lane_keep_tolerance_m: float = 0.5
    # through traffic: a moving vehicle that stays in the lane the cluster left this far past
    # the farthest point where a swerving vehicle left it drove through where an obstacle
    # would stand (the lane is open: a keep-right or an overtaking, not an avoidance)
    swerve_pass_m: float = 30.0
    # the obstacle search region runs along the vacated lane from the cluster's box to where
    # traffic re-enters that lane past the last swerve, or at most this far past the box
    region_max_m: float = 300.0
    # a swerve: lane changes the same way out of one lane at most this far apart along it
    # (drivers leave a blocked lane from a few metres to over a hundred before it) ...
    swerve_spread_m: float = 30.0
    # ... and at most this long apart (chained: traffic keeps arriving at a lasting obstacle)
    swerve_gap_s: float = 20.0
    # an obstacle that traffic avoided is still there this long after the last swerve: a
    # vehicle driving through the vacated lane within it shows the lane open
    swerve_persist_s: float = 30.0
    # a stretch of the vacated lane shorter than this cannot hold an obstacle with the room
    # drivers leave around it (bodies count up to where their centre leaves the lane)
    swerve_min_gap_m: float = 4.0
    # a vehicle that leaves a lane at most this long after it entered it (by a lane change or
    # through a junction) was passing through it (crossing the lanes, returning to its own
    # after an overtaking, choosing its lane after a junction): it avoided nothing there
    lane_settle_s: float = 15.0
    # the side traffic keeps to by law ("right": CARLA's towns, SUMO, most countries; "left";
    # "none"): a lane change towards it is the default, one away from it needs a reason
    keep_side: str = "right"


@dataclass(frozen=True)
class ClusterConfig:
    """DBSCAN of event start locations per behaviour in a sliding window.

    Window and min_samples are the paper's. The paper's eps was 2.7 m in CARLA towns; SUMO
    drivers start their lane changes around an obstacle spread over ~20 m of road, where 2.7 m
    found one of the two sample obstacles and 5 m found both (docs/config.md).
    """

    window_s: float = 20.0
    step_s: float = 2.0
    eps_m: float = 5.0
    min_samples: int = 2


@dataclass(frozen=True)
class InvokeConfig:
    mode: str = "always"  # "always" | "uncertainty"
    threshold: str = "dynamic"  # "dynamic" | "static" | "calibrated"
    static_threshold: float = 0.4
    dynamic_fraction: float = 1.0  # threshold = fraction * mean uncertainty over the bag
    calibrated_quantile: float = 0.95  # "calibrated": this quantile on the model's validation
    spread_s: float = 0.0  # an uncertain frame also invokes the frames this close to it
    # "aleatoric" | "epistemic" | "distance" (feature density) | "temporal" (answer's spread)
    uncertainty: str = "aleatoric"
    # "all" | "not_red": only the frames where the light model claims "not red" (the rules
    # then look for a red it missed; a red claim is never checked). The model's errors under
    # camera noise are misses, as in the paper's Table 3 (docs/evaluation.md)
    claims: str = "all"


@dataclass(frozen=True)
class PerceptionConfig:
    enabled: bool = False  # run the offline traffic-light model (adds offline/traffic_light)
    light_model: str = "tl_evidential"
    behaviour_source: str = "trajectory"  # "trajectory" | "model"
    behaviour_model: str = "behaviour_resnext"
    # the bird's-eye model on the six surround cameras (claim stream offline/objects, and the
    # obstacle gate of --invoke uncertainty); "" does not run it
    bev_model: str = "bev_lss"
    batch: int = 64
    weights_dir: str = ""  # folder of `audit train --out`; empty: the shipped perception/weights


@dataclass(frozen=True)
class ReportConfig:
    min_severity: str = "warning"  # findings below it do not count for the exit code
    birdseye: bool = True
    max_pictures: int = 50
    clips: bool = True  # an animated GIF of the seconds around each pictured finding
    # Firings of one rule on one claim source with at most this many seconds without a firing
    # between them make one finding (its coverage says how much of the span fired). 0: every
    # gap splits. Flickering claims (an offline model's) otherwise give one finding per blip.
    # 1 s changes no finding on the sample and held-out label logs (docs/findings.md).
    merge_gap_s: float = 1.0
    # A log whose claimed frames were reasoned on less than this share (an uncertainty gate
    # or threshold that lets few frames through) is warned about in its report.md,
    # summary.json, run-summary.json and index.md: its few findings must not read as clean.
    min_reasoned_share: float = 0.5


@dataclass(frozen=True)
class AuditConfig:
    topics: Mapping[Role, str] = field(default_factory=lambda: dict(DEFAULT_TOPICS))
    align: AlignConfig = field(default_factory=AlignConfig)
    ingest: IngestConfig = field(default_factory=IngestConfig)
    signals: SignalConfig = field(default_factory=SignalConfig)
    clusters: ClusterConfig = field(default_factory=ClusterConfig)
    rules: tuple[str, ...] = ("traffic_light", "obstacle")
    rule_params: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    invoke: InvokeConfig = field(default_factory=InvokeConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    report: ReportConfig = field(default_factory=ReportConfig)
    frames_per_kb: int = 2000
    workers: int = 1

    def topic(self, role: Role) -> str:
        return self.topics.get(role, DEFAULT_TOPICS[role])


_SECTIONS: dict[str, type] = {
    "align": AlignConfig,
    "ingest": IngestConfig,
    "signals": SignalConfig,
    "clusters": ClusterConfig,
    "invoke": InvokeConfig,
    "perception": PerceptionConfig,
    "report": ReportConfig,
}
INVOKE_MODES = ("always", "uncertainty")
UNCERTAINTY_KINDS = ("aleatoric", "epistemic", "distance", "temporal")
INVOKE_CLAIMS = ("all", "not_red")
_CHOICES = {
    ("invoke", "mode"): INVOKE_MODES,
    ("invoke", "threshold"): ("dynamic", "static", "calibrated"),
    ("invoke", "uncertainty"): UNCERTAINTY_KINDS,
    ("invoke", "claims"): INVOKE_CLAIMS,
    ("perception", "behaviour_source"): ("trajectory", "model"),
    ("report", "min_severity"): ("info", "warning", "error"),
    ("signals", "keep_side"): ("right", "left", "none"),
}


_RANGES = {
    ("invoke", "calibrated_quantile"): (0.0, 1.0),
    ("report", "merge_gap_s"): (0.0, 3600.0),
    ("report", "min_reasoned_share"): (0.0, 1.0),
}
# Lower bounds of numeric keys; every key of [signals] (distances, speeds, angles, times) is
# at least 0. A negative tolerance or picture count would silently match or show nothing.
_AT_LEAST: dict[tuple[str, str], float] = {
    ("align", "tolerance_ms"): 0.0,
    ("ingest", "max_memory_mb"): 0,
    ("clusters", "window_s"): 0.0,
    ("clusters", "step_s"): 0.0,
    ("clusters", "eps_m"): 0.0,
    ("clusters", "min_samples"): 1,
    ("invoke", "dynamic_fraction"): 0.0,
    ("invoke", "spread_s"): 0.0,
    ("perception", "batch"): 1,
    ("report", "max_pictures"): 0,
}
_AT_LEAST_IN_SECTION = {"signals": 0.0}
_INFINITE_OK = {("invoke", "static_threshold")}  # inf: never invoke, -inf: every frame
# Upper bounds: a loop, a window or an array follows from most numbers (a look-ahead of
# `lookahead_s` frames, `batch` images at once), so a huge value is an OverflowError or a
# hang, never a setting. Generous: ten times or more the largest value anyone would mean.
MAX_SECONDS = 3600.0  # any duration (`*_s`): an hour
_AT_MOST: dict[tuple[str, str], float] = {
    ("align", "tolerance_ms"): 60_000.0,
    ("ingest", "max_memory_mb"): 1 << 24,  # 16 TiB
    ("clusters", "window_s"): MAX_SECONDS,
    ("clusters", "step_s"): MAX_SECONDS,
    ("clusters", "eps_m"): 1000.0,
    ("clusters", "min_samples"): 100_000,
    ("invoke", "static_threshold"): math.inf,
    ("invoke", "dynamic_fraction"): 1e6,
    ("invoke", "spread_s"): MAX_SECONDS,
    ("perception", "batch"): 4096,
    ("report", "max_pictures"): 100_000,
}
# [signals] by unit (the suffix of the key's name): durations, distances, speeds, angles
_AT_MOST_BY_SUFFIX = {
    "_s": MAX_SECONDS,
    "_m": 10_000.0,
    "_mps": 100.0,
    "_mps2": 100.0,
    "_deg": 360.0,
}
MAX_FRAMES_PER_KB = 1_000_000
MAX_WORKERS = 256


def _at_most(section: str, key: str) -> float | None:
    if (section, key) in _AT_MOST:
        return _AT_MOST[(section, key)]
    if section == "signals":
        return next((v for k, v in _AT_MOST_BY_SUFFIX.items() if key.endswith(k)), None)
    return None


def parse_topic_overrides(items: list[str] | tuple[str, ...]) -> dict[Role, str]:
    """`ROLE=NAME` strings (from --topic) to a role mapping."""
    out: dict[Role, str] = {}
    for item in items:
        role_name, sep, topic = item.partition("=")
        if not sep or not topic:
            raise ConfigError(f"--topic {item!r}: expected ROLE=NAME, e.g. ego_odometry=/odom")
        out[_role(role_name.strip(), f"--topic {item}")] = topic.strip()
    return out


def _role(name: str, where: str) -> Role:
    try:
        return Role(name)
    except ValueError:
        roles = ", ".join(r.value for r in Role)
        raise ConfigError(f"{where}: unknown role {name!r}; roles are: {roles}") from None


def _section(cls: type, values: Mapping[str, Any], where: str, section: str) -> Any:
    known = {f.name: f for f in fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        if key not in known:
            raise ConfigError(f"{where}: unknown key {key!r}; known keys: {', '.join(known)}")
        default = getattr(cls(), key)
        if isinstance(default, bool):
            ok = isinstance(value, bool)
        elif isinstance(default, int | float):
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if ok and isinstance(default, int) and isinstance(value, float):
                ok = value.is_integer()  # 2.5 samples is a mistake, not 2
            value = type(default)(value) if ok else value
        else:
            ok = isinstance(value, type(default))
        if not ok:
            raise ConfigError(f"{where}.{key}: expected {type(default).__name__}, got {value!r}")
        if (
            isinstance(value, float)
            and not math.isfinite(value)
            and (math.isnan(value) or (section, key) not in _INFINITE_OK)
        ):
            raise ConfigError(f"{where}.{key}: expected a finite number, got {value!r}")
        low = _AT_LEAST.get((section, key), _AT_LEAST_IN_SECTION.get(section))
        number = isinstance(value, int | float) and not isinstance(value, bool)
        if number:
            _check_range(f"{where}.{key}", value, low, _at_most(section, key))
        bounds = _RANGES.get((section, key))
        if bounds and not bounds[0] <= value <= bounds[1]:
            raise ConfigError(f"{where}.{key}: {value!r} is not in [{bounds[0]}, {bounds[1]}]")
        choices = _CHOICES.get((section, key))
        if choices and value not in choices:
            raise ConfigError(f"{where}.{key}: {value!r} is not one of {', '.join(choices)}")
        kwargs[key] = value
    return cls(**kwargs)


def _check_range(name: str, value: float, low: float | None, high: float | None) -> None:
    """One line naming the key and its allowed range when `value` is outside it."""
    if (low is None or value >= low) and (high is None or value <= high):
        return
    allowed = f"; allowed: [{'-inf' if low is None else f'{low:g}'}, {high:g}]" if high else ""
    if low is not None and value < low:
        raise ConfigError(f"{name}: must be at least {low}, got {value!r}{allowed}")
    raise ConfigError(f"{name}: {value!r} is too large{allowed}")


def config_from_mapping(data: Mapping[str, Any], where: str = "config") -> AuditConfig:
    """Build a config from parsed TOML; every unknown section or key is a ConfigError."""
    cfg = AuditConfig()
    changes: dict[str, Any] = {}
    for key, value in data.items():
        if key == "topics":
            if not isinstance(value, Mapping):
                raise ConfigError(f'{where}: [topics] must be a table of role = "topic"')
            topics = dict(cfg.topics)
            for role_name, topic in value.items():
                if not isinstance(topic, str) or not topic:
                    raise ConfigError(f"{where}: [topics].{role_name} must be a topic name")
                topics[_role(role_name, f"{where}: [topics]")] = topic
            changes["topics"] = topics
        elif key in _SECTIONS:
            if not isinstance(value, Mapping):
                raise ConfigError(f"{where}: [{key}] must be a table")
            changes[key] = _section(_SECTIONS[key], value, f"{where}: [{key}]", key)
        elif key == "rules":
            if not isinstance(value, Mapping):
                raise ConfigError(f"{where}: [rules.PACK] tables hold rule-pack parameters")
            params: dict[str, Mapping[str, Any]] = {}
            for pack, pvalues in value.items():
                if pack == "packs":
                    if not isinstance(pvalues, list) or not all(
                        isinstance(p, str) for p in pvalues
                    ):
                        raise ConfigError(f"{where}: rules.packs must be a list of pack names")
                    changes["rules"] = tuple(pvalues)
                    continue
                if not isinstance(pvalues, Mapping):
                    raise ConfigError(f"{where}: [rules.{pack}] must be a table")
                params[pack] = dict(pvalues)
            changes["rule_params"] = params
        elif key in ("frames_per_kb", "workers"):
            high = MAX_FRAMES_PER_KB if key == "frames_per_kb" else MAX_WORKERS
            if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= high:
                raise ConfigError(
                    f"{where}: {key} must be a positive integer, at most {high}; got {value!r}"
                )
            changes[key] = value
        else:
            known = ["topics", "rules", "frames_per_kb", "workers", *_SECTIONS]
            raise ConfigError(f"{where}: unknown key {key!r}; known: {', '.join(known)}")
    return dataclasses.replace(cfg, **changes)


def load_config(path: str | Path | None) -> AuditConfig:
    if path is None:
        return AuditConfig()
    p = Path(path)
    if p.exists() and not p.is_file():  # a FIFO would block the read, a device never end it
        raise ConfigError(f"{p}: not a regular file; a config is read from a TOML file")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{p}: config file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{p}: cannot read config file ({err})") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{p}: not valid TOML ({err})") from err
    return config_from_mapping(data, where=str(p))


def pack_name(rule: str) -> str:
    """The name of a pack as `--rules` names it: itself, or the stem of a .dl/.toml path."""
    if rule.endswith((".dl", ".toml")) or "/" in rule:
        return Path(rule).stem
    return rule


def _check_rule_params(cfg: AuditConfig, source: str | None = None) -> None:
    """Parameters for a pack that does not exist are a typo, not a setting to ignore (those of
    a registered pack this run does not use may stay, for the runs that do)."""
    if not cfg.rule_params:
        return
    from datalog import list_packs

    known = list(dict.fromkeys([*list_packs(), *cfg.rules, *map(pack_name, cfg.rules)]))
    for name in cfg.rule_params:
        if name not in known:
            where = f"{source}: " if source else ""
            raise ConfigError(
                f"{where}[rules.{name}]: no rule pack named {name!r}; packs: {', '.join(known)} "
                "(a pack of your own takes its parameters under its name, the stem of the path "
                "given to --rules)"
            )


def build_config(args: argparse.Namespace) -> AuditConfig:
    """The config file, then the command-line options on top."""
    cfg = load_config(getattr(args, "config", None))
    topics = dict(cfg.topics)
    topics.update(parse_topic_overrides(getattr(args, "topic", []) or []))
    changes: dict[str, Any] = {"topics": topics}
    if getattr(args, "rules", None):
        changes["rules"] = tuple(dict.fromkeys(args.rules))  # a pack named twice runs once
    if getattr(args, "perception", False):
        changes["perception"] = dataclasses.replace(cfg.perception, enabled=True)
    invoke: InvokeConfig = cfg.invoke
    if getattr(args, "invoke", None):
        invoke = dataclasses.replace(invoke, mode=args.invoke)
    if getattr(args, "threshold", None):
        if args.threshold in ("dynamic", "calibrated"):
            invoke = dataclasses.replace(invoke, threshold=args.threshold)
        else:
            try:
                value = float(args.threshold)
            except ValueError:
                value = math.nan
            if math.isnan(value):
                raise ConfigError(
                    f"--threshold {args.threshold!r}: expected 'dynamic', 'calibrated' or a number"
                )
            invoke = dataclasses.replace(invoke, threshold="static", static_threshold=value)
    if getattr(args, "uncertainty", None):
        invoke = dataclasses.replace(invoke, uncertainty=args.uncertainty)
    if getattr(args, "invoke_claims", None):
        invoke = dataclasses.replace(invoke, claims=args.invoke_claims)
    changes["invoke"] = invoke
    merge_gap = getattr(args, "merge_gap", None)
    if merge_gap is not None:
        if not 0.0 <= merge_gap <= 3600.0:
            raise ConfigError(f"--merge-gap {merge_gap}: expected seconds in [0, 3600]")
        changes["report"] = dataclasses.replace(cfg.report, merge_gap_s=merge_gap)
    if getattr(args, "workers", None) is not None:
        if not 1 <= args.workers <= MAX_WORKERS:
            raise ConfigError(f"--workers {args.workers}: expected 1 to {MAX_WORKERS}")
        changes["workers"] = args.workers
    cfg = dataclasses.replace(cfg, **changes)
    _check_rule_params(cfg, getattr(args, "config", None))
    if cfg.invoke.mode == "uncertainty" and not cfg.perception.enabled:
        raise ConfigError("--invoke uncertainty needs model uncertainty: add --perception")
    return cfg
