"""Label errors injected into the claim streams, and the manifest that records each one.

Traffic-light flips: runs of 1-3 s where `/labels/traffic_light` says green for a true red or
red for a true green. A share (`evidence_fraction`) is placed where behaviour contradicts the
wrong label. Obstacle misses: the scenario's obstacle is left out of `/labels/objects` while
it is within range of the ego. `evidence` in the manifest is defined from simulator truth
(docs/simulate.md):

- flip of a true red (claimed green): the flip lasts longer than a driver's reaction time
  (`REACTION_S`) and the ego stands (< 0.5 m/s) within 30 m of the stop line on every frame of
  it: a driver shown green for longer than it takes to react would have moved;
- flip of a true green (claimed red): when the flip begins the ego could still stop before
  that light's line at its own vType's braking `a` (`v^2 / 2a <= d`), and during the flip it
  crosses the line at >= 2 m/s, or comes so near it that fast (>= 2 m/s) that it no longer
  could (`v^2 / 2d > a`): it went on under a red it had room to stop for. Where the flip
  replaces a green the claim already showed for that light (a change in mid-approach, not the
  claim's first frame), the ego is given a reaction time `t` (`REACTION_S`) to answer it: it
  must have been able to stop after reacting (`v t + v^2 / 2a <= d`), and coming too near
  counts only from `t` into the flip. Not braking within a reaction time of a change is what a
  driver who saw it does too; a light first claimed red is one the driver saw on its way in,
  long before the claim began. A crossing after
  the claim has turned back to green, by an ego that could still stop when it turned, is what
  a driver shown that claim does;
- obstacle miss: at least two road users (the ego included) left the obstacle's lane within
  200 m upstream of it before the miss ended, while within the ego's object range (a change
  into its lane, or between two other lanes, avoids nothing).

These rest on simulator truth and the physics of the ego's own driving, never on the auditor's
rules or their thresholds. Flips are placed with the looser test used before 2026-12-20
(`_placement_evidence`), so the same seed still writes the same bag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from audit.scoring.manifest import MANIFEST_COLUMNS as REQUIRED_MANIFEST_COLUMNS
from audit.sim.config import SimConfig
from audit.sim.fleet import ego_decel_mps2
from audit.sim.truth import write_csv
from audit.sim.world import GREEN, RED, Frame, Trace
from datalog.vocab import LightState

LIGHT_SOURCE = "/labels/traffic_light"
OBJECT_SOURCE = "/labels/objects"
# the columns `audit eval` requires, then the simulator's extras
MANIFEST_COLUMNS = (
    *REQUIRED_MANIFEST_COLUMNS,
    "light_id",
    "true_state",
    "claimed_state",
    "track_id",
    "x_m",
    "y_m",
    "evidence_detail",
)
STAND_SPEED_MPS = 0.5
STAND_DIST_M = 30.0
CROSS_SPEED_MPS = 2.0
# frame counts at 10 Hz; multiplied by `SimConfig.frame_scale` at other rates
CROSS_AFTER_FRAMES = 30  # 3 s: where flips that behaviour may contradict are placed
# a driver's perception-reaction time to a light's change: the 1.0 s of the ITE formula for
# yellow intervals (y = t + v / 2a); a stand shorter than this under a green contradicts nothing
REACTION_S = 1.0
MIN_FLIP_FRAMES, MAX_FLIP_FRAMES = 10, 30
FLIP_GAP_FRAMES = 10  # 1 s clear between flips
WINDOW_STRIDE_FRAMES = 5


@dataclass(frozen=True)
class Injection:
    kind: str  # traffic_light_flip | obstacle_missing
    source: str
    first_frame: int
    last_frame: int
    evidence: bool
    light_id: int = 0
    true_state: int = -1
    claimed_state: int = -1
    track_id: int = 0
    x_m: float = math.nan
    y_m: float = math.nan
    detail: str = ""


@dataclass(frozen=True)
class Labels:
    """What the label streams say per frame, as edits of the truth."""

    light_state: np.ndarray  # int, claimed state per frame
    obstacle_hidden: np.ndarray  # bool, the obstacle is left out of /labels/objects
    injections: tuple[Injection, ...]


def crossing_frames(trace: Trace) -> dict[int, int]:
    """Frame -> light id where the ego crosses that light's stop line moving."""
    out: dict[int, int] = {}
    frames = trace.frames
    for k in range(1, len(frames)):
        prev, cur = frames[k - 1], frames[k]
        left_light = prev.has_light and (not cur.has_light or cur.light_id != prev.light_id)
        if left_light and prev.stop_dist_m < 6.0 and cur.ego_speed_mps >= CROSS_SPEED_MPS:
            out[k] = prev.light_id
    return out


def flip_evidence(
    trace: Trace,
    crossings: dict[int, int],
    start: int,
    stop: int,
    decel_mps2: float,
    step_s: float = 0.1,
) -> bool:
    """The manifest's `evidence` of a flip [start, stop): behaviour under it contradicts the
    claim (the module doc). `decel_mps2` is the ego's own comfortable braking."""
    frames = trace.frames[start:stop]
    f0 = trace.frames[start]
    if f0.light_state == RED:
        return (stop - start) * step_s > REACTION_S + 1e-9 and all(
            f.ego_speed_mps < STAND_SPEED_MPS and f.stop_dist_m <= STAND_DIST_M for f in frames
        )
    if not (f0.has_light and math.isfinite(f0.stop_dist_m)):
        return False
    # a red that replaces a green the ego was already shown is a change it needs a reaction
    # time to answer; a red shown from the claim's first frame is a light it saw on its way in
    prev = trace.frames[start - 1] if start > 0 else None
    changed = prev is not None and prev.has_light and prev.light_id == f0.light_id
    reaction_s = REACTION_S if changed else 0.0
    if _cannot_stop(f0, decel_mps2, reaction_s):
        return False  # a red that begins here cannot be obeyed: going on contradicts nothing
    react = round(reaction_s / step_s)
    for k, f in enumerate(frames, start):
        if crossings.get(k) == f0.light_id:
            return True
        if k - start < react:
            continue  # not braking yet is what a driver who has seen the red does meanwhile
        same_light = f.has_light and f.light_id == f0.light_id
        if same_light and f.ego_speed_mps >= CROSS_SPEED_MPS and _cannot_stop(f, decel_mps2):
            return True
    return False


def _cannot_stop(f: Frame, decel_mps2: float, reaction_s: float = 0.0) -> bool:
    """The ego can no longer stop before the line at decel_mps2 (or is past it), braking at
    once or, with `reaction_s`, after reacting that long at its speed (the stopping distance
    v t + v^2 / 2a of the ITE formula)."""
    d = f.stop_dist_m - f.ego_speed_mps * reaction_s
    return d <= 0.0 or f.ego_speed_mps**2 / (2.0 * d) > decel_mps2


def _placement_evidence(
    trace: Trace, crossings: dict[int, int], start: int, stop: int, scale: int = 1
) -> bool:
    """Where flips that behaviour may contradict are placed: the test that defined the
    evidence until 2026-12-20 (a true green's crossing up to 3 s after the flip counted, a true
    red's stand whatever the flip's length), kept so that a seed places the same flips."""
    f0 = trace.frames[start]
    if f0.light_state == RED:
        return all(
            f.ego_speed_mps < STAND_SPEED_MPS and f.stop_dist_m <= STAND_DIST_M
            for f in trace.frames[start:stop]
        )
    horizon = min(len(trace.frames), stop + CROSS_AFTER_FRAMES * scale)
    return any(crossings.get(k) == f0.light_id for k in range(start, horizon))


def _runs(trace: Trace, scale: int = 1) -> list[tuple[int, int]]:
    """Maximal [start, stop) runs of one governing light in one red or green state."""
    runs: list[tuple[int, int]] = []
    key_prev: tuple[int, int] | None = None
    for k, f in enumerate(trace.frames):
        key = (f.light_id, f.light_state) if f.has_light and f.light_state in (RED, GREEN) else None
        if key is not None and key == key_prev:
            runs[-1] = (runs[-1][0], k + 1)
        elif key is not None:
            runs.append((k, k + 1))
        key_prev = key
    return [r for r in runs if r[1] - r[0] >= MIN_FLIP_FRAMES * scale]


def choose_flips(
    trace: Trace, cfg: SimConfig, rng: np.random.Generator, crossings: dict[int, int]
) -> list[tuple[int, int]]:
    """Non-overlapping [start, stop) flip windows; a share of them where evidence exists.

    `crossings` is `crossing_frames(trace)`.
    """
    n_target = round(cfg.flip_rate_per_min * len(trace.frames) * cfg.step_s / 60.0)
    if cfg.flip_rate_per_min > 0:
        n_target = max(1, n_target)
    scale = cfg.frame_scale
    runs = _runs(trace, scale)
    if n_target == 0 or not runs:
        return []
    windows: list[tuple[int, int, bool]] = []
    for a, b in runs:
        for length in (MAX_FLIP_FRAMES * scale, 20 * scale, MIN_FLIP_FRAMES * scale):
            for s in range(a, b - length + 1, WINDOW_STRIDE_FRAMES * scale):
                found = _placement_evidence(trace, crossings, s, s + length, scale)
                windows.append((s, s + length, found))
    n_ev = round(n_target * cfg.evidence_fraction)
    ev = [w for w in windows if w[2]]
    other = [w for w in windows if not w[2]]
    chosen: list[tuple[int, int]] = []
    gap = FLIP_GAP_FRAMES * scale
    _take(chosen, ev, n_ev, rng, gap)
    _take(chosen, other, n_target - len(chosen), rng, gap)
    _take(chosen, ev + other, n_target - len(chosen), rng, gap)  # too few of one kind: any
    return sorted(chosen)


def _take(
    chosen: list[tuple[int, int]],
    pool: list[tuple[int, int, bool]],
    want: int,
    rng: np.random.Generator,
    gap: int = FLIP_GAP_FRAMES,
) -> None:
    """Add up to `want` windows from `pool` that keep `gap` frames (1 s) clear of every
    chosen one."""
    added = 0
    for i in rng.permutation(len(pool)) if pool and want > 0 else []:
        s, e, _ = pool[int(i)]
        if all(e + gap <= cs or s >= ce + gap for cs, ce in chosen):
            chosen.append((s, e))
            added += 1
            if added >= want:
                return


def inject(trace: Trace, cfg: SimConfig) -> Labels:
    """Decide every label error of the run (deterministic for the seed)."""
    rng = np.random.default_rng([cfg.seed, 7])
    n = len(trace.frames)
    state = np.array([f.light_state for f in trace.frames], dtype=np.int64)
    crossings = crossing_frames(trace)
    injections: list[Injection] = []
    for s, e in choose_flips(trace, cfg, rng, crossings):
        true = int(state[s])
        claimed = GREEN if true == RED else RED
        state[s:e] = claimed
        evidence = flip_evidence(trace, crossings, s, e, ego_decel_mps2(cfg), cfg.step_s)
        f = trace.frames[s]
        reason = "ego stands near the line" if true == RED else "ego goes on under the red"
        injections.append(
            Injection(
                "traffic_light_flip",
                LIGHT_SOURCE,
                s,
                e - 1,
                evidence,
                light_id=f.light_id,
                true_state=true,
                claimed_state=claimed,
                x_m=f.ego_x_m,
                y_m=f.ego_y_m,
                detail=reason if evidence else "",
            )
        )
    hidden = np.zeros(n, dtype=bool)
    if trace.obstacle is not None and cfg.obstacle_missing:
        # hidden exactly while the obstacle is published (within the ego's object range)
        hidden = np.array([any(o.injected for o in f.objects) for f in trace.frames], dtype=bool)
        for a, b in _true_runs(hidden):
            changers = _visible_lane_changers(trace, b)
            ob = trace.obstacle
            injections.append(
                Injection(
                    "obstacle_missing",
                    OBJECT_SOURCE,
                    a,
                    b - 1,
                    len(changers) >= 2,
                    track_id=ob.id,
                    x_m=ob.x_m,
                    y_m=ob.y_m,
                    detail=f"{len(changers)} road users left its lane before it",
                )
            )
    injections.sort(key=lambda i: (i.first_frame, i.kind))
    return Labels(state, hidden, tuple(injections))


def _true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    runs: list[tuple[int, int]] = []
    for k, on in enumerate(mask.tolist()):
        if on and (not runs or runs[-1][1] != k):
            runs.append((k, k + 1))
        elif on:
            runs[-1] = (runs[-1][0], k + 1)
    return runs


def _visible_lane_changers(trace: Trace, b: int) -> set[str]:
    """Road users that left the obstacle's lane upstream of it (within 200 m: the trace's
    lane_changes) before frame `b` (the end of the stretch it is hidden in), each the ego or
    within its object range then. The obstacle stands still for the whole drive, so a swerve
    the ego saw before the stretch began is evidence for the whole stretch; one after it is
    not (the ego has passed)."""
    out: set[str] = set()
    lane = trace.obstacle.lane if trace.obstacle is not None else -1
    for frame, vid, from_lane, _to in trace.lane_changes:
        if frame >= b or from_lane != lane:
            continue
        visible = vid == "ego" or any(o.sumo_id == vid for o in trace.frames[frame].objects)
        if visible:
            out.add(vid)
    return out


def write_manifest(path: Path, trace: Trace, labels: Labels) -> Path:
    """One CSV row per injected error; written to a temporary name, then renamed."""
    stamps = [f.stamp_ns for f in trace.frames]
    rows = (
        [
            i.kind,
            i.source,
            stamps[i.first_frame],
            stamps[i.last_frame],
            i.first_frame,
            i.last_frame,
            "true" if i.evidence else "false",
            i.light_id or "",
            _state_name(i.true_state),
            _state_name(i.claimed_state),
            i.track_id or "",
            _num(i.x_m),
            _num(i.y_m),
            i.detail,
        ]
        for i in labels.injections
    )
    return write_csv(path, MANIFEST_COLUMNS, rows)


def _state_name(code: int) -> str:
    return LightState.from_msg(code).value if code >= 0 else ""


def _num(v: float) -> str:
    return "" if math.isnan(v) else f"{v:.2f}"
