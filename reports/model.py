"""What the pipeline hands the reports floor: plain, frozen data, nothing to compute.

`BagReport` carries one bag's findings, its per-frame verdicts, a JSON-able summary and, per
finding, a `Scene` snapshot for the bird's-eye picture. The writers only format these.

Verdicts are a `list[FrameVerdict]` (not a DataFrame): the reasoning floor produces them as
such and frames.csv is a plain projection of their fields.

The summary is filled by the pipeline; the writers read these keys when present (every key is
optional; a missing one is written as "not recorded")::

    {
      "bag": "town01_seed3",
      "findings": 4,                                   # summary_counts() fills the counts
      "by_rule_source": [{"rule_id": ..., "source": ..., "findings": 2, "frames": 57}],
      "by_severity": {"warning": 4},
      "coverage": {ROLE: {"topic": ..., "present": bool, "usable": bool, "messages": int,
                          "matched_frames": int, "error": str}},
      "inputs": {"path": ..., "config": ...},
      "versions": {"commonsense-audit": ..., "pyDatalog": ...},
      "run_time_s": 3.2,
      "frames_total": 1200,
      "frames_reasoned": 1200,
      "invocation": {"uncertainty": "aleatoric", "threshold": "calibrated",   # only when the
                     "threshold_value": -0.918, "spread_s": 0.0},            # gate is on
      "warnings": ["..."]
    }
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from datalog.findings import Finding, FrameVerdict


class BoxKind(StrEnum):
    """What a box in a bird's-eye scene stands for (sets its colour in the picture)."""

    VEHICLE = "vehicle"
    PEDESTRIAN = "pedestrian"
    OTHER = "other"  # unclassified road users
    CLAIMED = "claimed"  # an object the audited claim stream reports
    MISSING = "missing"  # an object the evidence implies but the claim stream lacks
    ANIMAL = "animal"  # a small unknown object (derived_object_msgs UNKNOWN_SMALL): an animal
    OBSTACLE = "obstacle"  # a medium or big unknown object, a barrier: debris, a blockage


class BoxRole(StrEnum):
    """What a box is to the finding (sets its outline in the picture)."""

    NONE = ""
    WITNESS = "witness"  # a vehicle the finding's evidence names (the lead, ...)
    MEMBER = "cluster member"  # a member of a cluster the finding's evidence names


@dataclass(frozen=True)
class SceneBox:
    """One oriented box in the map frame (x east, y north, yaw counter-clockwise from x)."""

    track_id: int
    x_m: float
    y_m: float
    yaw_rad: float
    length_m: float
    width_m: float
    kind: BoxKind = BoxKind.VEHICLE
    highlighted: bool = False  # a witness named in the finding's evidence
    role: BoxRole = BoxRole.NONE  # witness or cluster member (role WITNESS when only highlighted)
    speed_mps: float = 0.0
    trail: tuple[tuple[float, float], ...] = ()  # its recent positions, oldest first

    @property
    def shown_role(self) -> BoxRole:
        if self.role != BoxRole.NONE:
            return BoxRole(self.role)
        return BoxRole.WITNESS if self.highlighted else BoxRole.NONE


# eq=False: numpy arrays do not compare to one bool; scenes are compared by identity.
@dataclass(frozen=True, eq=False)
class Scene:
    """The world around the ego at one frame of a finding (the frame that carries its
    contradiction for the picture, each frame of its clip), for one bird's-eye picture."""

    frame: int
    stamp_ns: int
    ego_x_m: float
    ego_y_m: float
    ego_yaw_rad: float
    boxes: tuple[SceneBox, ...] = ()
    junctions: tuple[np.ndarray, ...] = ()  # each of shape (n, 2), map frame
    stop_line: tuple[tuple[float, float], tuple[float, float]] | None = None  # two end points
    region: np.ndarray | None = None  # (4, 2) corners of an obstacle finding's search region
    ego_length_m: float = 4.6
    ego_width_m: float = 2.0
    view_half_m: float = 50.0  # the picture shows the centre ± this many metres
    time_s: float | None = None  # seconds into the log
    ego_trail: tuple[tuple[float, float], ...] = ()  # the ego's recent positions, oldest first
    traffic: np.ndarray | None = None  # (n, 2) where road users drove around then: the roads
    obstacle_xy: tuple[float, float] | None = None  # the finding's estimated obstacle
    centre_xy: tuple[float, float] | None = None  # the picture's centre; None: the ego
    why: str = ""  # why this frame was chosen, said in the report


@dataclass(frozen=True)
class BagReport:
    """Everything the writers need for one bag."""

    bag: str  # the folder name under the output directory
    path: str  # the input log
    findings: Sequence[Finding] = ()
    verdicts: Sequence[FrameVerdict] = ()
    scenes: Mapping[int, Scene] = field(default_factory=dict)  # finding index -> scene
    summary: Mapping[str, object] = field(default_factory=dict)  # JSON-able, see module doc
    clips: Mapping[int, Sequence[Scene]] = field(default_factory=dict)  # index -> clip frames


def summary_counts(findings: Sequence[Finding]) -> dict[str, object]:
    """The count keys of the summary ("findings", "by_rule_source", "by_severity").

    The pipeline merges these into `BagReport.summary`; kept here so every caller counts alike.
    """
    groups: dict[tuple[str, str], list[Finding]] = {}
    for f in findings:
        groups.setdefault((f.rule_id, f.source), []).append(f)
    by_rule_source = [
        {
            "rule_id": rule_id,
            "source": source,
            "findings": len(items),
            "frames": sum(f.frames for f in items),
        }
        for (rule_id, source), items in sorted(groups.items())
    ]
    severities = Counter(str(f.severity) for f in findings)
    return {
        "findings": len(findings),
        "by_rule_source": by_rule_source,
        "by_severity": dict(sorted(severities.items())),
    }
