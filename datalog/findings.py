"""The findings schema: what every rule pack produces and every report writer reads."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from datalog.vocab import Severity

# Column order of findings.csv; the documented, stable schema (docs/findings.md).
FINDING_COLUMNS: tuple[str, ...] = (
    "bag",
    "rule_id",
    "source",
    "first_frame",
    "last_frame",
    "start_ns",
    "end_ns",
    "claimed",
    "inferred",
    "confidence",
    "severity",
    "explanation",
    "chain",
    "evidence",
    # appended (issue 15): time into the log, the light, the estimated obstacle position
    "start_s",
    "end_s",
    "light_id",
    "obstacle_x_m",
    "obstacle_y_m",
)
# The columns of findings.csv before `start_s` was appended: files with only these still load.
FINDING_COLUMNS_V1: tuple[str, ...] = FINDING_COLUMNS[: FINDING_COLUMNS.index("start_s")]


@dataclass(frozen=True)
class Finding:
    """One incident: a run of consecutive frames where one rule fires on one claim stream."""

    bag: str
    rule_id: str  # prefixed by its pack: "traffic_light.…", "obstacle.…"
    source: str  # the claim stream, e.g. "/labels/traffic_light"
    first_frame: int
    last_frame: int
    start_ns: int
    end_ns: int
    claimed: str
    inferred: str
    confidence: float  # 0..1, a support score (datalog.incidents), not a probability
    explanation: str  # one sentence built from the evidence
    severity: Severity = Severity.WARNING
    chain: tuple[str, ...] = ()  # sub-rules that fired, in the order they support the finding
    evidence: Mapping[str, object] = field(default_factory=dict)  # JSON-able witnesses
    start_s: float | None = None  # seconds from the log's first frame to first_frame
    end_s: float | None = None  # ... to last_frame
    light_id: str = ""  # the light(s) the incident is about, ", "-joined; "" for other packs
    obstacle_x_m: float | None = None  # the estimated obstacle position (map frame)
    obstacle_y_m: float | None = None

    @property
    def frames(self) -> int:
        return self.last_frame - self.first_frame + 1


@dataclass(frozen=True)
class FrameVerdict:
    """Per frame and claim stream: what was claimed, what the rules inferred, the correction.

    `inferred` is "" where no rule infers a value; `corrected` is the inferred value wherever
    there is one, else the claim (the paper's step 5: where logic and claim disagree, the
    logic wins). The fields after `corrected` are optional (docs/findings.md, frames.csv).
    """

    frame: int
    stamp_ns: int
    source: str
    claimed: str
    inferred: str
    corrected: str
    time_s: float | None = None  # seconds into the log
    reasoned: bool = True  # False: the reasoning did not run on this frame (the gate)
    light_id: int | None = None  # the light the stream claims on this frame (light streams)
    objects: int | None = None  # how many objects the stream lists on this frame
    obstacle_x_m: float | None = None  # the estimated obstacle the stream lacks (map frame)
    obstacle_y_m: float | None = None


@dataclass(frozen=True)
class ClaimStream:
    """One audited claim stream, frame by frame over the whole log (the pipeline's projection
    of its table, so the reasoning floor can list every frame, reasoned on or not).

    `kind` is "light" (a traffic-light stream: `claimed` holds its state per frame, "none"
    where it claims no light) or "objects" (an object list: its claim is that no obstacle
    other than the listed ones is there, `ObstacleClaim.NONE` on every frame).
    """

    source: str
    kind: str
    claimed: tuple[str, ...]
    light_ids: tuple[int, ...] | None = None  # per frame, 0 where none (light streams)
    objects: tuple[int, ...] | None = None  # per frame (object streams)
