"""`read_log`: one log in, `LogTables` out, every stream aligned to the ego odometry clock."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from audit.errors import IngestError
from audit.ingest import decode as dec
from audit.ingest import fastimages, fastobjects
from audit.ingest.align import carried_forward, expand_rows, nearest_within, unmatched
from audit.ingest.batch import FIXED_KINDS, BatchAcc, FixedAcc
from audit.ingest.container import Channel, Container, Decode, TopicError, brief
from audit.ingest.formats import open_container
from audit.ingest.geometry import (
    approximate_junctions,
    empty_lights,
    governing_table,
    junctions_frame,
    lights_table,
)
from audit.ingest.images import image_size
from audit.ingest.tables import (
    DEFAULT_TOPICS,
    EGO_COLUMNS,
    LIGHT_CLAIM_COLUMNS,
    LIGHT_CLAIM_ROLES,
    LIGHT_STATUS_COLUMNS,
    OBJECT_CLAIM_ROLES,
    OBJECT_COLUMNS,
    CameraFrames,
    LogTables,
    Role,
    RoleCoverage,
)

Progress = Callable[[int, int], None]

ODOMETRY = "nav_msgs/msg/Odometry"
OBJECT_ARRAY = "derived_object_msgs/msg/ObjectArray"
LIGHT_CLAIM = "audit_msgs/msg/TrafficLightClaim"
ROLE_TYPES: dict[Role, str] = {
    Role.EGO_ODOMETRY: ODOMETRY,
    Role.EGO_INFO: "carla_msgs/msg/CarlaEgoVehicleInfo",
    Role.OBJECTS: OBJECT_ARRAY,
    Role.CAMERA: "sensor_msgs/msg/Image",
    Role.CAMERA_COMPRESSED: "sensor_msgs/msg/CompressedImage",
    Role.LIGHT_INFO: "carla_msgs/msg/CarlaTrafficLightInfoList",
    Role.JUNCTIONS: "audit_msgs/msg/JunctionArray",
    Role.LABEL_LIGHT: LIGHT_CLAIM,
    Role.PERCEPTION_LIGHT: LIGHT_CLAIM,
    Role.LABEL_OBJECTS: OBJECT_ARRAY,
    Role.PERCEPTION_OBJECTS: OBJECT_ARRAY,
    Role.TRUTH_LIGHT: LIGHT_CLAIM,
    Role.TRUTH_OBJECTS: OBJECT_ARRAY,
    Role.LIGHT_STATUS: "carla_msgs/msg/CarlaTrafficLightStatusList",
}
MAX_TOPICS_LISTED = 12


@dataclass
class _Read:
    """What reading one role's topic gave."""

    role: Role
    topic: str
    present: bool
    acc: Any = None
    failed: int = 0
    slow: int = -1  # messages a batch decoder left to rosbags (-1: no batch decoder)
    error: str = ""

    @property
    def messages(self) -> int:
        return len(self.acc) if self.acc is not None else 0

    @property
    def usable(self) -> bool:
        return self.present and self.messages > 0 and not self.error

    @property
    def slow_path(self) -> int:
        """Messages of a hot topic decoded one by one (all of them without a batch decoder)."""
        if self.slow >= 0:
            return self.slow
        hot = ROLE_TYPES[self.role] in (ODOMETRY, OBJECT_ARRAY, LIGHT_CLAIM, fastimages.TYPE)
        return self.messages + self.failed if hot else 0


def normalise_type(msgtype: str) -> str:
    """``pkg/Name`` (ROS1 style) and ``pkg/msg/Name`` compare equal."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


def read_log(
    path: str | Path,
    topics: Mapping[Role, str],
    *,
    tolerance_ms: float = 60.0,
    progress: Progress | None = None,
) -> LogTables:
    """Read one log (ROS1 .bag, rosbag2 folder, bare .mcap / .db3) into aligned tables.

    Raises IngestError only when the log cannot be audited at all (unreadable container,
    the required ego odometry missing or undecodable); any other lost topic is recorded in
    `coverage` and `warnings`.
    """
    p = Path(path)
    names = {role: topics.get(role, DEFAULT_TOPICS[role]) for role in Role}
    container = open_container(p)
    try:
        return _read(container, p, names, tolerance_ms, progress)
    except IngestError:
        raise
    except Exception as err:  # a bug or an unforeseen reader failure: still one clear line
        raise IngestError(f"{p}: cannot read the log: {brief(err)}") from err
    finally:
        container.close()


def _read(
    container: Container,
    path: Path,
    names: dict[Role, str],
    tolerance_ms: float,
    progress: Progress | None,
) -> LogTables:
    channels = _channels(container, path)
    ego_topic = names[Role.EGO_ODOMETRY]
    if ego_topic not in channels:
        raise IngestError(_missing_ego(path, ego_topic, channels))
    total = sum(channels[t].msgcount for t in set(names.values()) if t in channels)
    ticker = _Ticker(progress, total)
    reads = {role: _read_role(container, channels, role, names[role], ticker) for role in Role}
    ticker.finish()
    ego_read = reads[Role.EGO_ODOMETRY]
    if not ego_read.usable:
        why = ego_read.error or "no messages"
        raise IngestError(
            f"{path}: required role ego_odometry: topic '{ego_topic}': {why}; "
            f"remap it with --topic ego_odometry=NAME"
        )
    return _assemble(path, reads, container.notes, round(tolerance_ms * 1e6))


def _channels(container: Container, path: Path) -> dict[str, Channel]:
    try:
        return container.channels()
    except Exception as err:
        raise IngestError(f"{path}: cannot list the log's topics: {brief(err)}") from err


def _missing_ego(path: Path, topic: str, channels: Mapping[str, Channel]) -> str:
    # Odometry topics first: they are the likely remap targets
    listed = sorted(channels.values(), key=lambda c: (c.msgtype != ODOMETRY, c.topic))
    items = [f"{c.topic} [{c.msgtype}]" for c in listed[:MAX_TOPICS_LISTED]]
    if len(listed) > MAX_TOPICS_LISTED:
        items.append(f"... {len(listed) - MAX_TOPICS_LISTED} more")
    inside = f"topics in the log: {', '.join(items)}" if items else "the log has no topics"
    return (
        f"{path}: required role ego_odometry: topic '{topic}' not found ({inside}); "
        f"remap it with --topic ego_odometry=NAME"
    )


class _Ticker:
    """Calls progress(done, total) every few hundred messages."""

    def __init__(self, progress: Progress | None, total: int) -> None:
        self.progress = progress
        self.total = max(total, 1)
        self.done = 0

    def tick(self) -> None:
        self.done += 1
        if self.progress is not None and self.done % 500 == 0:
            self.progress(min(self.done, self.total), self.total)

    def finish(self) -> None:
        if self.progress is not None:
            self.progress(self.total, self.total)


def _new_acc(role: Role, channel: Channel, container: Container) -> Any:
    kind = ROLE_TYPES[role]
    batch = _batch_acc(kind, channel, container)
    if batch is not None:
        return batch
    if kind == OBJECT_ARRAY:
        return dec.ObjectAcc()
    factories: dict[str, Callable[[], Any]] = {
        ODOMETRY: dec.OdometryAcc,
        LIGHT_CLAIM: dec.LightClaimAcc,
        ROLE_TYPES[Role.EGO_INFO]: dec.EgoInfoAcc,
        ROLE_TYPES[Role.LIGHT_INFO]: dec.LightInfoAcc,
        ROLE_TYPES[Role.JUNCTIONS]: dec.JunctionAcc,
        ROLE_TYPES[Role.LIGHT_STATUS]: dec.StatusAcc,
        ROLE_TYPES[Role.CAMERA]: lambda: dec.ImageAcc(compressed=False),
        ROLE_TYPES[Role.CAMERA_COMPRESSED]: lambda: dec.ImageAcc(compressed=True),
    }
    return factories[kind]()


def _batch_acc(
    kind: str, channel: Channel, container: Container
) -> BatchAcc | fastimages.FastImageAcc | None:
    """The batch decoder of a hot topic whose connections share one definition that has
    every field the role reads; None: every message goes through rosbags."""
    if kind not in (OBJECT_ARRAY, fastimages.TYPE) and kind not in FIXED_KINDS:
        return None
    store = fastobjects.fast_layout(container, channel.topic)
    if store is None:
        return None
    if kind == fastimages.TYPE:
        ok = fastimages.fits(store.fielddefs)
        return fastimages.FastImageAcc(store, container.ros1) if ok else None
    if kind == OBJECT_ARRAY:
        if not fastobjects.fits(store.fielddefs):
            return None
        return fastobjects.ObjectsAcc(store, container.ros1)
    fixed = FIXED_KINDS[kind]
    return FixedAcc(store, container.ros1, fixed) if fixed.fits(store.fielddefs) else None


def _prepare(
    container: Container, channels: Mapping[str, Channel], role: Role, topic: str
) -> _Read:
    """A role's read before its messages: absent, of the wrong type, or with its decoder."""
    channel = channels.get(topic)
    if channel is None:
        return _Read(role, topic, present=False)
    expected = ROLE_TYPES[role]
    bad = [t for t in channel.msgtypes if normalise_type(t) != expected]
    if bad:
        return _Read(role, topic, True, error=f"type {bad[0]}, expected {expected}")
    result = _Read(role, topic, True)
    try:
        result.acc = _new_acc(role, channel, container)
    except TopicError as err:
        result.error = str(err)
    return result


def _read_role(
    container: Container, channels: Mapping[str, Channel], role: Role, topic: str, ticker: _Ticker
) -> _Read:
    result = _prepare(container, channels, role, topic)
    if result.acc is None or result.error:
        return result
    feed = _Feed(result, ticker)
    try:
        for ns, _msgtype, decode, raw in container.messages(result.topic):
            if not feed(ns, decode, raw):
                break
    except TopicError as err:
        feed.end(err)
        return result
    feed.end(None)
    return result


class _Feed:
    """One role's messages into its accumulator: a message that does not decode costs that
    message only; a decoded one that does not fit the role ends the role with an error."""

    def __init__(self, result: _Read, ticker: _Ticker) -> None:
        self.result = result
        self.ticker = ticker
        self.acc = result.acc
        self.batch = isinstance(self.acc, (BatchAcc, fastimages.FastImageAcc))
        self.first_failure = ""
        self.stopped = False

    def __call__(self, ns: int, decode: Decode, raw: bytes) -> bool:
        """False: the role takes no more messages."""
        self.ticker.tick()
        if self.batch:
            # its definition has every field of the role, so every decoded message fits
            self.acc.push(raw, ns, decode)
            return True
        try:
            msg = decode(raw)
        except Exception as err:  # a message that does not decode costs that message only
            self.result.failed += 1
            self.first_failure = self.first_failure or brief(err)
            return True
        try:
            self.acc.add(msg, ns)
        except (AttributeError, TypeError, ValueError) as err:
            self.result.error = f"messages do not fit role {self.result.role.value}: {brief(err)}"
            self.stopped = True
            return False
        return True

    def end(self, error: TopicError | None) -> None:
        """The topic ended (`error`: cut by it; the messages before it are kept)."""
        r = self.result
        if self.batch:
            self.acc.flush()
            r.failed, r.slow, self.first_failure = (
                self.acc.failed,
                self.acc.slow,
                self.acc.first_failure,
            )
        if self.stopped:
            return
        if error is not None:
            r.error = str(error)
        elif r.failed and not len(self.acc):
            r.error = f"all {r.failed} messages failed to decode ({self.first_failure})"


# --- assembling the tables ----------------------------------------------------------------


def _assemble(path: Path, reads: dict[Role, _Read], notes: list[str], tol_ns: int) -> LogTables:
    warnings = list(dict.fromkeys(notes))
    cov: dict[Role, RoleCoverage] = {}
    odom = reads[Role.EGO_ODOMETRY]
    ego = _ego_table(odom.acc, warnings, f"{path}: role {odom.role.value}: topic '{odom.topic}'")
    n = len(ego)
    frame_ns = ego["stamp_ns"].to_numpy(dtype=np.int64)
    cov[Role.EGO_ODOMETRY] = _coverage(reads[Role.EGO_ODOMETRY], n, 0)

    has_info = _static(reads[Role.EGO_INFO], cov, n)
    ego_id: int | None = reads[Role.EGO_INFO].acc.ego_id if has_info else None

    objects = _objects(reads[Role.OBJECTS], frame_ns, tol_ns, cov, warnings, ego_id, path)
    if objects is None:
        objects = _empty(OBJECT_COLUMNS)
    object_claims: dict[str, pd.DataFrame] = {}
    for role in OBJECT_CLAIM_ROLES:
        table = _objects(reads[role], frame_ns, tol_ns, cov, warnings, path=path)
        if table is not None:
            object_claims[reads[role].topic] = table
    light_claims: dict[str, pd.DataFrame] = {}
    for role in LIGHT_CLAIM_ROLES:
        table = _light_claims(reads[role], frame_ns, tol_ns, cov)
        if table is not None:
            light_claims[reads[role].topic] = table
    truth_light = _light_claims(reads[Role.TRUTH_LIGHT], frame_ns, tol_ns, cov)
    truth_objects = _objects(reads[Role.TRUTH_OBJECTS], frame_ns, tol_ns, cov, warnings, path=path)

    lights = empty_lights()
    if _static(reads[Role.LIGHT_INFO], cov, n):
        lights = lights_table(reads[Role.LIGHT_INFO].acc.lights)
    junctions, approximated = _junctions(reads[Role.JUNCTIONS], lights, cov, n, warnings)
    status = _status(reads[Role.LIGHT_STATUS], frame_ns, cov)
    camera = _camera(reads, frame_ns, tol_ns, cov, warnings)

    for role, r in reads.items():
        cov.setdefault(role, _coverage(r, 0, 0))
        if r.error:
            warnings.append(f"{path}: role {role.value}: topic '{r.topic}': {r.error}")
        elif r.present and r.failed:
            warnings.append(
                f"{path}: role {role.value}: topic '{r.topic}': "
                f"{r.failed} messages failed to decode"
            )
    # Evidence the rules lean on. A missing claim stream is not warned about one by one (the
    # coverage lists it); the pipeline warns once when a log has no claim stream at all.
    for role in (Role.OBJECTS, Role.LIGHT_INFO):
        if not reads[role].present:
            warnings.append(
                f"{path}: role {role.value}: topic '{reads[role].topic}' not in the log"
            )
    return LogTables(
        bag=path.stem if path.is_file() else path.name,
        path=str(path),
        ego=ego,
        ego_id=ego_id,
        objects=objects,
        object_claims=object_claims,
        light_claims=light_claims,
        lights=lights,
        governing=governing_table(ego, lights),
        junctions=junctions,
        junctions_approximated=approximated,
        camera=camera,
        truth_light=truth_light,
        truth_objects=truth_objects,
        coverage={role: cov[role] for role in Role},
        warnings=tuple(warnings),
        light_status=status,
    )


def _coverage(r: _Read, matched: int, unmatched_n: int) -> RoleCoverage:
    return RoleCoverage(
        role=r.role,
        topic=r.topic,
        present=r.present,
        messages=r.messages,
        failed=r.failed,
        matched_frames=matched,
        unmatched=unmatched_n,
        error=r.error,
        slow_path=r.slow_path,
    )


def _empty(columns: Mapping[str, str]) -> pd.DataFrame:
    return pd.DataFrame({k: pd.Series(dtype=v) for k, v in columns.items()})


POSE_COLUMNS = ("x_m", "y_m", "yaw_rad", "speed_mps")  # a row without these cannot be placed


def _finite_rows(cols: Mapping[str, np.ndarray]) -> np.ndarray:
    """Per row: its pose and speed are finite numbers (a damaged message can decode to NaN,
    infinities or 1e308, which would poison every distance computed from it)."""
    n = len(next(iter(cols.values()))) if cols else 0
    ok = np.ones(n, dtype=bool)
    with np.errstate(invalid="ignore", over="ignore"):
        for key in POSE_COLUMNS:
            if key in cols:
                values = np.asarray(cols[key], dtype=np.float64)
                ok &= np.isfinite(values) & (np.abs(values) < MAX_COORD)
    return ok


MAX_COORD = 1e9  # metres, m/s or radians: beyond this a value is damage, not a drive


def _ego_table(acc: dec.OdometryAcc, warnings: list[str], where: str = "") -> pd.DataFrame:
    """The ego's frames; `where` (the log and topic) names them in a warning."""
    cols = acc.columns()
    ok = _finite_rows(cols)
    if len(ok) and not ok.any():
        # no frame can be placed: nothing is left to audit (every signal is built on the ego)
        raise IngestError(
            f"{where}: all {len(ok)} messages have a non-finite pose or speed (damaged data); "
            "no frame to audit"
        )
    if not ok.all():
        cols = {k: v[ok] for k, v in cols.items()}
        warnings.append(
            f"{where}: {int((~ok).sum())} messages with a non-finite pose or speed dropped "
            "(damaged data)"
        )
    stamps = cols["stamp_ns"]
    warnings.extend(_clock_warnings(np.asarray(stamps, dtype=np.int64), where))
    if len(stamps) > 1 and np.any(np.diff(stamps) < 0):
        # frames must follow time for alignment; bag order is kept where stamps agree
        order = np.argsort(stamps, kind="stable")
        cols = {k: v[order] for k, v in cols.items()}
        warnings.append("ego odometry stamps are out of order; frames sorted by header stamp")
    df = pd.DataFrame({"frame": np.arange(len(stamps), dtype=np.int64), **cols})
    return df.astype(EGO_COLUMNS)[list(EGO_COLUMNS)]


CLOCK_JUMP_S = 60.0  # a step of the ego clock longer than this is a jump, not a frame


def _clock_warnings(stamps_ns: np.ndarray, where: str) -> list[str]:
    """What is odd about the ego clock: every stamp equal, stamps repeated (each message
    written twice), steps of more than CLOCK_JUMP_S (a clock reset, a damaged stamp). The log
    is still audited: frames follow the messages, and durations come from the median step."""
    if len(stamps_ns) < 2:
        return []
    if stamps_ns.min() == stamps_ns.max():
        return [
            f"{where}: all {len(stamps_ns)} stamps are equal: the clock shows no time passing, "
            "so durations assume 0.1 s a frame"
        ]
    out = []
    step = np.diff(np.sort(stamps_ns))
    repeated = int((step == 0).sum())
    if repeated:
        out.append(
            f"{where}: {repeated} of {len(stamps_ns)} messages repeat an earlier stamp "
            "(messages recorded twice?); each is a frame of its own"
        )
    jumps = np.flatnonzero(step > CLOCK_JUMP_S * 1e9)
    if len(jumps):
        out.append(
            f"{where}: the clock jumps {len(jumps)} time(s) by more than {CLOCK_JUMP_S:g} s "
            f"(the largest {step[jumps].max() / 1e9:.3g} s, after frame {int(jumps[0])}): a "
            "clock reset or damaged stamps; time spans across a jump mean nothing"
        )
    return out


def _static(r: _Read, cov: dict[Role, RoleCoverage], n_frames: int) -> bool:
    """Latched topics hold for the whole log once seen."""
    cov[r.role] = _coverage(r, n_frames if r.usable else 0, 0)
    return r.usable


def _objects(
    r: _Read,
    frame_ns: np.ndarray,
    tol_ns: int,
    cov: dict[Role, RoleCoverage],
    warnings: list[str],
    drop_id: int | None = None,
    path: Path | None = None,
) -> pd.DataFrame | None:
    if not r.usable:
        cov[r.role] = _coverage(r, 0, 0)
        return None
    arrays: dec.ObjectArrays = r.acc.arrays()
    choice = nearest_within(frame_ns, arrays.stamps_ns, tol_ns)
    cov[r.role] = _coverage(r, int((choice >= 0).sum()), unmatched(choice, len(arrays.stamps_ns)))
    frames, rows = expand_rows(choice, arrays.starts, arrays.counts)
    data: dict[str, np.ndarray] = {"frame": frames, "stamp_ns": arrays.stamps_ns[choice[frames]]}
    for key, values in arrays.rows.items():
        data[key] = values[rows]
    df = pd.DataFrame(data)
    ok = _finite_rows({k: df[k].to_numpy() for k in POSE_COLUMNS if k in df})
    if not ok.all():
        df = df[ok]
        warnings.append(
            f"{path}: role {r.role.value}: topic '{r.topic}': {int((~ok).sum())} object rows "
            "with a non-finite pose or speed dropped (damaged data)"
        )
    if drop_id is not None:
        df = df[df["track_id"] != drop_id]
    return df.reset_index(drop=True).astype(OBJECT_COLUMNS)[list(OBJECT_COLUMNS)]


def _light_claims(
    r: _Read, frame_ns: np.ndarray, tol_ns: int, cov: dict[Role, RoleCoverage]
) -> pd.DataFrame | None:
    if not r.usable:
        cov[r.role] = _coverage(r, 0, 0)
        return None
    cols = r.acc.columns()
    choice = nearest_within(frame_ns, cols["stamp_ns"], tol_ns)
    cov[r.role] = _coverage(r, int((choice >= 0).sum()), unmatched(choice, len(cols["stamp_ns"])))
    frames = np.flatnonzero(choice >= 0)
    picked = choice[frames]
    data = {"frame": frames.astype(np.int64), **{k: v[picked] for k, v in cols.items()}}
    return pd.DataFrame(data).astype(LIGHT_CLAIM_COLUMNS)[list(LIGHT_CLAIM_COLUMNS)]


def _junctions(
    r: _Read,
    lights: pd.DataFrame,
    cov: dict[Role, RoleCoverage],
    n_frames: int,
    warnings: list[str],
) -> tuple[pd.DataFrame, bool]:
    if _static(r, cov, n_frames):
        return junctions_frame(r.acc.junctions), False
    if len(lights):
        warnings.append(
            f"no junction topic '{r.topic}': junctions approximated around "
            f"{len(lights)} traffic-light trigger volumes"
        )
        return approximate_junctions(lights), True
    return junctions_frame([]), False


def _status(r: _Read, frame_ns: np.ndarray, cov: dict[Role, RoleCoverage]) -> pd.DataFrame | None:
    """Sparse light states carried forward: one row per frame and light."""
    if not r.usable:
        cov[r.role] = _coverage(r, 0, 0)
        return None
    acc: dec.StatusAcc = r.acc
    msg_ns = np.asarray(acc.stamps, dtype=np.int64)
    choice = carried_forward(frame_ns, msg_ns)
    cov[r.role] = _coverage(r, int((choice >= 0).sum()), unmatched(choice, len(msg_ns)))
    # a status message carries only the lights that changed: fold them into full states,
    # lights in the order they first appear (a dict's order), each carried forward
    order = np.argsort(msg_ns, kind="stable")
    dicts = [acc.states[i] for i in order.tolist()]
    sizes = np.fromiter(map(len, dicts), dtype=np.int64, count=len(dicts))
    ids = np.asarray([light_id for d in dicts for light_id in d], dtype=np.int64)
    codes: dict[str, int] = {}  # state -> its code, in order of first appearance
    state_of = np.asarray([codes.setdefault(st, len(codes)) for d in dicts for st in d.values()])
    known, first = np.unique(ids, return_index=True)
    rank = np.empty(len(known), dtype=np.int64)  # a light's column: its first appearance
    rank[np.argsort(first, kind="stable")] = np.arange(len(known))
    col = rank[np.searchsorted(known, ids)] if len(ids) else np.zeros(0, dtype=np.int64)
    at_msg = np.repeat(np.arange(len(dicts), dtype=np.int64), sizes)
    seen = np.zeros(len(order), dtype=np.int64)  # lights seen up to each message
    states = np.full((len(order), len(known)), -1, dtype=np.int64)
    if len(ids):
        states[at_msg, col] = state_of
        np.maximum.at(seen, at_msg, col + 1)
        seen = np.maximum.accumulate(seen)
        # carry each light's last state forward over the messages that leave it out
        rows = np.where(states >= 0, np.arange(len(order))[:, None], -1)
        states = np.take_along_axis(states, np.maximum.accumulate(rows, axis=0).clip(0), axis=0)
    light_ids = np.empty(len(known), dtype=np.int64)  # per column
    light_ids[rank] = known
    order_pos = np.empty(len(msg_ns), dtype=np.int64)
    order_pos[order] = np.arange(len(msg_ns))
    frames = np.flatnonzero(choice >= 0)
    at = order_pos[choice[frames]]
    n = seen[at]
    light_col = _ranges_from_zero(n)
    at_row = np.repeat(at, n)
    state_names = np.asarray(list(codes), dtype=object)
    df = pd.DataFrame(
        {
            "frame": np.repeat(frames, n).astype(np.int64),
            "light_id": light_ids[light_col],
            "state": state_names[states[at_row, light_col]]
            if len(codes)
            else light_col.astype(object),
        }
    )
    return df.astype(LIGHT_STATUS_COLUMNS)


def _ranges_from_zero(counts: np.ndarray) -> np.ndarray:
    """0 .. counts[k] - 1 for every k, concatenated."""
    ends = np.cumsum(counts)
    out: np.ndarray = np.arange(int(ends[-1]) if len(ends) else 0, dtype=np.int64)
    out -= np.repeat(ends - counts, counts)
    return out


def _camera(
    reads: dict[Role, _Read],
    frame_ns: np.ndarray,
    tol_ns: int,
    cov: dict[Role, RoleCoverage],
    warnings: list[str],
) -> CameraFrames | None:
    """Compressed images where usable, else raw ones; either is enough."""
    chosen: CameraFrames | None = None
    for role in (Role.CAMERA_COMPRESSED, Role.CAMERA):
        r = reads[role]
        refused = r.acc.refused if isinstance(r.acc, dec.ImageAcc) else 0
        if refused and not r.messages and not r.error:
            r.error = f"all {refused} images refused by their size ({r.acc.refused_why})"
        if not r.usable or chosen is not None:
            cov[role] = _coverage(r, 0, 0)
            continue
        acc: dec.ImageAcc = r.acc
        stamps = np.asarray(acc.stamps, dtype=np.int64)
        choice = nearest_within(frame_ns, stamps, tol_ns)
        cov[role] = _coverage(r, int((choice >= 0).sum()), unmatched(choice, len(stamps)))
        if acc.skipped:
            warnings.append(
                f"camera topic '{r.topic}': "
                f"{acc.skipped} images of another encoding or size skipped"
            )
        if acc.refused:
            warnings.append(
                f"camera topic '{r.topic}': {acc.refused} images refused by their size, "
                f"before decoding (the first: {acc.refused_why})"
            )
        width, height = acc.width, acc.height
        if acc.compressed:
            width, height = image_size(acc.payloads[0])
            if not width:
                r.error = f"first {acc.encoding} image cannot be decoded"
                cov[role] = dataclasses.replace(cov[role], error=r.error)
                continue
        frames = np.flatnonzero(choice >= 0)
        picked = choice[frames]
        chosen = CameraFrames(
            frames=frames.astype(np.int64),
            stamps_ns=stamps[picked],
            encoding=acc.encoding,
            width=width,
            height=height,
            payloads=tuple(acc.payloads[i] for i in picked),
        )
    return chosen
