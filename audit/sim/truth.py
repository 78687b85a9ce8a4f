"""Ground-truth behaviours from what SUMO itself knows, and frame-level scoring against them.

Per vehicle (the ego and every vehicle the bag publishes, per frame while in range) the
simulator records its SUMO lane id. From those, per frame:

1. on an internal (junction) lane: the direction SUMO gives the link that lane belongs to
   (`lane.getLinks`): 's' STRAIGHT, 'l'/'L' TURN_LEFT, 'r'/'R' TURN_RIGHT, 't' (a U-turn,
   which in right-hand traffic turns through the left) TURN_LEFT, anything else LANE_FOLLOW;
2. around a lane-index change on one normal edge: CHANGE_LANE_LEFT (the index grows: SUMO
   numbers lanes from the right) or CHANGE_LANE_RIGHT. SUMO's default lane-change model moves
   a vehicle to the next lane within one step, so the event is given a nominal span of
   `LANE_CHANGE_HALF_FRAMES` frames either side of the step (clipped to that edge);
3. otherwise LANE_FOLLOW.

No STOP: SUMO has no notion of it beyond the speed; scoring maps STOP predictions to
LANE_FOLLOW (standing in a lane is following it in the paper's six classes).

`<stem>.behaviours.csv` beside the bag holds one row per event: track_id (the ObjectArray id,
the ego as -1), behaviour (a `datalog.vocab.Behaviour` value), first_frame, last_frame
(0-based odometry message index, inclusive). A track out of range for a frame or more starts
a new event.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from audit.atomic import write_text_atomic
from audit.errors import SimulationError
from audit.sim.world import CLS_CAR, CLS_TRUCK, Trace
from datalog.vocab import PAPER_BEHAVIOURS, Behaviour

EGO_TRACK_ID = -1  # as audit.signals.EGO_TRACK_ID
TRUTH_COLUMNS: tuple[str, ...] = ("track_id", "behaviour", "first_frame", "last_frame")
LANE_CHANGE_HALF_FRAMES = 5  # 0.5 s at 10 Hz either side of SUMO's one-step lane change
TRUTH_CLASSES = frozenset({CLS_CAR, CLS_TRUCK})  # vehicles; an animal obstacle is left out
_DIRECTION = {
    "s": Behaviour.STRAIGHT,
    "l": Behaviour.TURN_LEFT,
    "L": Behaviour.TURN_LEFT,
    "t": Behaviour.TURN_LEFT,
    "r": Behaviour.TURN_RIGHT,
    "R": Behaviour.TURN_RIGHT,
}
NO_LABEL = "none"  # a ground-truth sample a source says nothing about


@dataclass(frozen=True)
class TruthEvent:
    track_id: int
    behaviour: Behaviour
    first_frame: int
    last_frame: int


def behaviours_path(bag: Path) -> Path:
    """`<bag name>.behaviours.csv` beside the bag (shared by its .bag and .mcap)."""
    return bag.with_name(f"{bag.stem}.behaviours.csv")


def lane_observations(trace: Trace) -> dict[int, list[tuple[int, str]]]:
    """Per track id: (frame, SUMO lane id) for every frame it is published, ego as -1."""
    out: dict[int, list[tuple[int, str]]] = {EGO_TRACK_ID: []}
    for k, f in enumerate(trace.frames):
        out[EGO_TRACK_ID].append((k, f"{f.ego_road}_{f.ego_lane}"))
        for o in f.objects:
            if o.classification in TRUTH_CLASSES:
                out.setdefault(o.id, []).append((k, f"{o.road}_{o.lane}"))
    return out


def truth_events(trace: Trace) -> list[TruthEvent]:
    """Ground-truth behaviour events of every published vehicle, ordered by frame, track."""
    events: list[TruthEvent] = []
    half = max(1, round(LANE_CHANGE_HALF_FRAMES * 0.1 / trace.step_s))  # 0.5 s at any rate
    for track_id, obs in lane_observations(trace).items():
        events.extend(track_events(track_id, obs, trace.link_directions, half))
    events.sort(key=lambda e: (e.first_frame, e.track_id))
    return events


def track_events(
    track_id: int,
    observations: Sequence[tuple[int, str]],
    directions: dict[str, str],
    half_frames: int = LANE_CHANGE_HALF_FRAMES,
) -> list[TruthEvent]:
    """Events of one track from its (frame, lane id) observations in frame order."""
    out: list[TruthEvent] = []
    for run in _gap_free_runs(observations):
        frames = [k for k, _ in run]
        labels = _frame_labels([lane for _, lane in run], directions, half_frames)
        start = 0
        for i in range(1, len(labels) + 1):
            if i == len(labels) or labels[i] != labels[start]:
                out.append(TruthEvent(track_id, labels[start], frames[start], frames[i - 1]))
                start = i
    return out


def _gap_free_runs(obs: Sequence[tuple[int, str]]) -> list[list[tuple[int, str]]]:
    runs: list[list[tuple[int, str]]] = []
    for item in obs:
        if runs and item[0] == runs[-1][-1][0] + 1:
            runs[-1].append(item)
        else:
            runs.append([item])
    return runs


def _split_lane(lane_id: str) -> tuple[str, int]:
    edge, _, index = lane_id.rpartition("_")
    return edge, int(index) if index.isdigit() else 0


def _frame_labels(
    lanes: Sequence[str], directions: dict[str, str], half: int = LANE_CHANGE_HALF_FRAMES
) -> list[Behaviour]:
    """One behaviour per consecutive frame (see the module doc for the precedence)."""
    parts = [_split_lane(lane) for lane in lanes]
    edges = [e for e, _ in parts]
    labels = [Behaviour.LANE_FOLLOW] * len(lanes)
    for i in range(1, len(parts)):
        (e0, i0), (e1, i1) = parts[i - 1], parts[i]
        if e0 != e1 or i0 == i1 or e1.startswith(":"):
            continue
        change = Behaviour.CHANGE_LANE_LEFT if i1 > i0 else Behaviour.CHANGE_LANE_RIGHT
        lo = i
        while lo > max(0, i - half) and edges[lo - 1] == e1:
            lo -= 1
        hi = i
        while hi < min(len(parts) - 1, i + half - 1) and edges[hi + 1] == e1:
            hi += 1
        labels[lo : hi + 1] = [change] * (hi - lo + 1)
    for i, (lane, edge) in enumerate(zip(lanes, edges)):
        if edge.startswith(":"):
            labels[i] = _DIRECTION.get(directions.get(lane, ""), Behaviour.LANE_FOLLOW)
    return labels


def write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[object]]) -> Path:
    """A CSV written to a temporary name, then renamed; never left half-written."""
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    try:
        write_text_atomic(path, buf.getvalue())
    except OSError as err:
        raise SimulationError(f"{path}: cannot write ({err})") from err
    return path


def write_behaviours(path: Path, events: Iterable[TruthEvent]) -> Path:
    """The events as CSV (TRUTH_COLUMNS); written to a temporary name, then renamed."""
    rows = ([e.track_id, e.behaviour.value, e.first_frame, e.last_frame] for e in events)
    return write_csv(path, TRUTH_COLUMNS, rows)


def read_behaviours(path: Path) -> pd.DataFrame:
    """A `<stem>.behaviours.csv` as a table with TRUTH_COLUMNS (ints and str)."""
    table = pd.read_csv(path, dtype={"behaviour": str})
    missing = [c for c in TRUTH_COLUMNS if c not in table.columns]
    if missing:
        raise ValueError(f"{path}: lacks columns {', '.join(missing)}")
    return table.astype({"track_id": "int64", "first_frame": "int64", "last_frame": "int64"})


def frame_labels(events: pd.DataFrame) -> pd.DataFrame:
    """Events (track_id, behaviour, first_frame, last_frame) -> one row per (track, frame).

    STOP becomes LANE_FOLLOW (the six paper classes have no stop). Where events of one track
    overlap, the later row wins.
    """
    if events.empty:
        return pd.DataFrame({"track_id": [], "frame": [], "behaviour": []}).astype(
            {"track_id": "int64", "frame": "int64", "behaviour": "str"}
        )
    first = events["first_frame"].to_numpy(np.int64)
    count = events["last_frame"].to_numpy(np.int64) - first + 1
    rows = np.repeat(np.arange(len(events)), count)
    offset = np.arange(len(rows)) - np.repeat(np.cumsum(count) - count, count)
    behaviour = events["behaviour"].astype(str).to_numpy()[rows]
    behaviour = np.where(behaviour == Behaviour.STOP.value, Behaviour.LANE_FOLLOW.value, behaviour)
    out = pd.DataFrame(
        {
            "track_id": events["track_id"].to_numpy(np.int64)[rows],
            "frame": first[rows] + offset,
            "behaviour": behaviour,
        }
    )
    return out.drop_duplicates(["track_id", "frame"], keep="last", ignore_index=True)


@dataclass(frozen=True)
class FrameScore:
    samples: int  # ground-truth (track, frame) samples
    covered: int  # of those, how many the source labels at all
    accuracy: float
    macro_f1: float  # over the paper classes present in truth or prediction
    f1: dict[str, float]  # per paper class (NaN: absent from both)
    support: dict[str, int]


def score_frames(truth: pd.DataFrame, predicted: pd.DataFrame) -> FrameScore:
    """Frame-level scores of predicted events against ground-truth events.

    Every ground-truth (track, frame) is one sample; a sample the prediction does not cover
    counts as wrong (label NO_LABEL, in no class).
    """
    t = frame_labels(truth)
    p = frame_labels(predicted).rename(columns={"behaviour": "predicted"})
    both = t.merge(p, on=["track_id", "frame"], how="left")
    y_true = both["behaviour"].astype(str).to_numpy()
    covered = both["predicted"].notna().to_numpy()
    y_pred = both["predicted"].fillna(NO_LABEL).astype(str).to_numpy()
    f1: dict[str, float] = {}
    support: dict[str, int] = {}
    for b in PAPER_BEHAVIOURS:
        is_t, is_p = y_true == b.value, y_pred == b.value
        tp = int(np.sum(is_t & is_p))
        n_t, n_p = int(is_t.sum()), int(is_p.sum())
        support[b.value] = n_t
        f1[b.value] = 2.0 * tp / (n_t + n_p) if n_t + n_p else float("nan")
    present = [v for v in f1.values() if not np.isnan(v)]
    return FrameScore(
        samples=len(y_true),
        covered=int(covered.sum()),
        accuracy=float(np.mean(y_true == y_pred)) if len(y_true) else float("nan"),
        macro_f1=float(np.mean(present)) if present else float("nan"),
        f1=f1,
        support=support,
    )
