"""The vocabulary shared by every floor: closed enums and the signal predicates.

The signal layer (`audit/signals/`) computes these relations vectorised and hands them to the
knowledge base as plain tuples; rule packs declare which of them they need. Every argument is
an `int` or a `str`: pyDatalog rounds floats to about 8 significant digits, so distances are
integer centimetres (`_cm`), speeds integer centimetres per second (`_cmps`) and frames the
0-based index of the ego odometry message. Sources are claim-stream names (topic names such
as ``/labels/traffic_light`` or ``offline/traffic_light``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class LightState(StrEnum):
    RED = "red"
    YELLOW = "yellow"
    GREEN = "green"
    OFF = "off"
    UNKNOWN = "unknown"

    @classmethod
    def from_msg(cls, value: int) -> LightState:
        """The state for a `TrafficLightClaim.state` / `CarlaTrafficLightStatus.state` code."""
        return _MSG_TO_STATE.get(int(value), cls.UNKNOWN)

    def to_msg(self) -> int:
        return _STATE_TO_MSG[self]


_MSG_TO_STATE = {
    0: LightState.RED,
    1: LightState.YELLOW,
    2: LightState.GREEN,
    3: LightState.OFF,
    4: LightState.UNKNOWN,
}
_STATE_TO_MSG = {v: k for k, v in _MSG_TO_STATE.items()}


class Behaviour(StrEnum):
    """Events of one road user. The first six are the paper's classes; STOP is the auditor's."""

    CHANGE_LANE_LEFT = "change_lane_left"
    CHANGE_LANE_RIGHT = "change_lane_right"
    TURN_LEFT = "turn_left"
    TURN_RIGHT = "turn_right"
    STRAIGHT = "straight"  # through a junction
    LANE_FOLLOW = "lane_follow"
    STOP = "stop"


PAPER_BEHAVIOURS: tuple[Behaviour, ...] = (
    Behaviour.CHANGE_LANE_LEFT,
    Behaviour.CHANGE_LANE_RIGHT,
    Behaviour.STRAIGHT,
    Behaviour.TURN_LEFT,
    Behaviour.TURN_RIGHT,
    Behaviour.LANE_FOLLOW,
)


class Severity(StrEnum):
    INFO = "info"
    WARNING = "warning"
    ERROR = "error"


class ObstacleClaim(StrEnum):
    """Values of `claimed` / `inferred` in obstacle findings."""

    NONE = "no_obstacle"
    OBSTACLE = "obstacle"


@dataclass(frozen=True)
class Predicate:
    name: str
    args: tuple[str, ...]  # argument names; suffix says the unit (_cm, _cmps, _deg)
    doc: str

    @property
    def arity(self) -> int:
        return len(self.args)


# Signal predicates: the only relations the signal layer may emit. F is the frame index,
# S a claim source, V / O a track id (int), C a cluster id (int), L a light id, J a junction id.
SIGNALS: dict[str, Predicate] = {
    p.name: p
    for p in (
        # --- claims (what the audit checks) -------------------------------------------------
        Predicate(
            "claim_light",
            ("F", "S", "State"),
            "source S claims the light governing the ego is State (a LightState value) at F; "
            "only frames where the claim says a light governs the ego",
        ),
        Predicate(
            "object_source",
            ("S",),
            "S is an object claim stream present in the log (labels or detections)",
        ),
        Predicate(
            "claimed_object_ahead",
            ("F", "S", "C", "O"),
            "source S claims object O inside the region ahead of lane-change cluster C at F",
        ),
        # --- ego and the light that governs it --------------------------------------------
        Predicate(
            "governed",
            ("F", "L", "Dist_cm"),
            "light L governs the ego at F (a trigger volume holds the ego, or a claim names L "
            "and the ego drives into L's junction within the approach limit), stop line Dist_cm "
            "ahead (negative: past it)",
        ),
        Predicate(
            "ego_waiting",
            ("F", "Dist_cm"),
            "the ego stands (and keeps standing over the look-ahead) Dist_cm before the stop line",
        ),
        Predicate(
            "ego_proceeds",
            ("F", "Dist_cm", "Speed_cmps"),
            "the ego moves at Speed_cmps, Dist_cm before the stop line, and crosses it within "
            "the look-ahead without stopping",
        ),
        Predicate("ego_in_junction", ("F", "J"), "the ego is inside junction J at F"),
        # --- the lead vehicle in the ego's lane --------------------------------------------
        Predicate(
            "lead_stopped",
            ("F", "V", "Dist_cm"),
            "lead vehicle V in the ego's lane stands (over the look-ahead) with its front "
            "Dist_cm before the stop line (negative: past it)",
        ),
        Predicate(
            "lead_proceeds",
            ("F", "V", "Speed_cmps"),
            "lead vehicle V in the ego's lane crosses the stop line moving within the look-ahead",
        ),
        Predicate(
            "blocker_ahead",
            ("F", "O", "Dist_cm"),
            "a pedestrian, animal or other non-vehicle object O stands in the ego's path, "
            "Dist_cm ahead, before the stop line",
        ),
        # --- cross traffic at the governed junction ------------------------------------------
        Predicate(
            "cross_flow",
            ("F", "C", "Members"),
            "behaviour cluster C of cross traffic (moving across the ego's path through the "
            "junction ahead) is active at F with Members vehicles",
        ),
        Predicate(
            "cross_moving",
            ("F", "V", "Speed_cmps"),
            "cross-traffic vehicle V moves inside the junction ahead at F",
        ),
        # --- behaviour clusters -------------------------------------------------------------
        Predicate(
            "lane_change_cluster",
            ("F", "C", "Behaviour", "Members"),
            "swerve C: lane changes of Members vehicles out of one lane near one place "
            "(Behaviour is a Behaviour value) is active at F (one fact per frame of its range)",
        ),
        Predicate(
            "cluster_junction_dist",
            ("C", "Dist_cm"),
            "the nearest junction lies Dist_cm from cluster C's location box",
        ),
        Predicate(
            "merge_ahead",
            ("C", "Dist_cm"),
            "the road narrows (a lane ends) Dist_cm ahead of cluster C",
        ),
        Predicate("ego_in_cluster", ("F", "C"), "the ego is a member of cluster C (at F)"),
        # --- appended ----------------------------------------------------------------------
        Predicate(
            "claim_light_soon",
            ("F", "S", "State"),
            "within the settle time after F, the claim of source S changes to State and holds "
            "it (the light is turning: behaviour may already follow the new state)",
        ),
        Predicate(
            "ego_stopping",
            ("F", "Gap_cm"),
            "the ego brakes at F and comes to a lasting stand Gap_cm before the stop line "
            "within the stop horizon, without crossing it",
        ),
        Predicate(
            "claim_turns_in_time",
            ("F", "S", "State"),
            "the ego proceeds at F; before it crosses the stop line the claim of source S last "
            "turns to State; from F to that turn the ego could still have stopped before the "
            "line, and it did not speed up under the claim (but to pull away from a stand as "
            "the change came)",
        ),
        Predicate(
            "junction_blocked",
            ("F", "V"),
            "road user V stands inside the junction ahead of the governed ego, in its corridor "
            "(its box centre in the junction polygon): the way through is blocked",
        ),
        Predicate(
            "claim_red_unstoppable",
            ("F", "S"),
            "source S claims red at F, that red followed its yellow and began where the ego "
            "could no longer stop before the line at a plausible deceleration (signals "
            "max_stop_decel_mps2)",
        ),
        Predicate(
            "region_observed",
            ("F", "C"),
            "the estimated obstacle position of lane-change cluster C (between where its "
            "members left their lane and where traffic returns into it) lies within the ego's "
            "object range at F: a claim stream could have seen an obstacle there",
        ),
        Predicate(
            "swerve_same_lane",
            ("C", "Members"),
            "Members vehicles of swerve C left the same lane (the vacated band: "
            "the members' median lateral before their change, +- a lane half width)",
        ),
        Predicate(
            "swerve_lane_used",
            ("C", "V"),
            "vehicle V drove on, moving, in the lane that swerve C's members left, and that "
            "lane was driven through without a gap from the swerve on to the farthest place "
            "an obstacle it avoided could stand (the lane is open there)",
        ),
        Predicate(
            "swerve_open_ended",
            ("C",),
            "nobody is seen driving in the lane that swerve C's members left again past the "
            "first stretch nobody drove through (no traffic returns past what they avoided, "
            "so no stretch is known where it stands)",
        ),
        Predicate(
            "swerve_obstacle_at",
            ("C", "X_cm", "Y_cm"),
            "the estimated position of what swerve C avoided (map frame): the middle of the "
            "first stretch of the lane its members left that nobody drove through",
        ),
    )
}


def check_fact_row(name: str, row: tuple[object, ...]) -> None:
    """Raise ValueError unless `row` fits predicate `name` (arity, int/str arguments only)."""
    pred = SIGNALS.get(name)
    if pred is None:
        raise ValueError(f"unknown signal predicate {name!r}")
    if len(row) != pred.arity:
        raise ValueError(f"{name} takes {pred.arity} arguments, got {len(row)}: {row!r}")
    for value in row:
        if isinstance(value, bool) or not isinstance(value, int | str):
            raise ValueError(f"{name}: arguments must be int or str, got {value!r}")
