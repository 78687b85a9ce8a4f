"""Message objects to column arrays, one accumulator per kind of message.

Accumulators only read attributes, so the same code serves ROS1 and ROS2 messages and any
definition that has the fields the contract names. An attribute that is missing means the
topic's type does not fit its role; the caller turns that into a lost topic.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from audit.ingest.image_header import header_size, image_size_error
from datalog.vocab import LightState

BOX = 1  # shape_msgs/SolidPrimitive.BOX


def stamp_ns(msg: Any, receive_ns: int) -> int:
    """header.stamp in ns where the message has a non-zero one, else the receive time."""
    header = getattr(msg, "header", None)
    if header is None:
        return receive_ns
    ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return ns if ns > 0 else receive_ns


def yaw_from_quaternion(x: np.ndarray, y: np.ndarray, z: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Heading (rotation about z) of quaternions, counter-clockwise from x."""
    with np.errstate(over="ignore", invalid="ignore"):  # damaged data: read.py drops it
        yaw: np.ndarray = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return yaw


def _norm(v: np.ndarray) -> np.ndarray:
    """Row norms (the twist's speed); damaged values overflow quietly, read.py drops them."""
    with np.errstate(over="ignore", invalid="ignore"):
        out: np.ndarray = np.linalg.norm(v, axis=1)
    return out


def _f(values: list[float]) -> np.ndarray:
    return np.asarray(values, dtype=np.float64)


def _i(values: list[int]) -> np.ndarray:
    return np.asarray(values, dtype=np.int64)


@dataclass
class OdometryAcc:
    """nav_msgs/Odometry: pose, heading from the quaternion, speed as the twist's norm."""

    stamps: list[int] = field(default_factory=list)
    vals: list[tuple[float, ...]] = field(default_factory=list)

    def add(self, msg: Any, receive_ns: int) -> None:
        p = msg.pose.pose.position
        q = msg.pose.pose.orientation
        v = msg.twist.twist.linear
        self.vals.append((p.x, p.y, q.x, q.y, q.z, q.w, v.x, v.y, v.z))
        self.stamps.append(stamp_ns(msg, receive_ns))

    def columns(self) -> dict[str, np.ndarray]:
        return odometry_columns(_i(self.stamps), np.asarray(self.vals, dtype=np.float64))

    def __len__(self) -> int:
        return len(self.stamps)


def odometry_columns(stamps: np.ndarray, vals: np.ndarray) -> dict[str, np.ndarray]:
    """`vals`: per message x, y, the quaternion (x, y, z, w), the twist's linear x, y, z."""
    a = vals.reshape(-1, 9)
    return {
        "stamp_ns": stamps,
        "x_m": a[:, 0],
        "y_m": a[:, 1],
        "yaw_rad": yaw_from_quaternion(a[:, 2], a[:, 3], a[:, 4], a[:, 5]),
        "speed_mps": _norm(a[:, 6:9]),
    }


@dataclass
class ObjectArrays:
    """ObjectArray messages flattened: per-message stamps and per-object rows with offsets."""

    stamps_ns: np.ndarray  # int64 (n_msgs,)
    starts: np.ndarray  # int64 (n_msgs,) first row of each message
    counts: np.ndarray  # int64 (n_msgs,)
    rows: dict[str, np.ndarray]  # track_id, classification, x_m, ... (n_rows,)

    @staticmethod
    def empty() -> ObjectArrays:
        z = np.zeros(0, dtype=np.int64)
        f = np.zeros(0, dtype=np.float64)
        rows: dict[str, np.ndarray] = {"track_id": z, "classification": z}
        rows.update({k: f for k in ("x_m", "y_m", "yaw_rad", "speed_mps", "length_m", "width_m")})
        return ObjectArrays(z, z, z, rows)


@dataclass
class ObjectAcc:
    """derived_object_msgs/ObjectArray, through the rosbags message objects (the slow path)."""

    stamps: list[int] = field(default_factory=list)
    counts: list[int] = field(default_factory=list)
    ints: list[tuple[int, int]] = field(default_factory=list)
    vals: list[tuple[float, ...]] = field(default_factory=list)

    def add(self, msg: Any, receive_ns: int) -> None:
        objs = msg.objects
        for o in objs:
            p = o.pose.position
            q = o.pose.orientation
            v = o.twist.linear
            dims = o.shape.dimensions
            box = int(o.shape.type) == BOX and len(dims) >= 2
            length, width = (float(dims[0]), float(dims[1])) if box else (np.nan, np.nan)
            self.ints.append((int(o.id), int(o.classification)))
            self.vals.append((p.x, p.y, q.x, q.y, q.z, q.w, v.x, v.y, v.z, length, width))
        self.stamps.append(stamp_ns(msg, receive_ns))
        self.counts.append(len(objs))

    def __len__(self) -> int:
        return len(self.stamps)

    def arrays(self) -> ObjectArrays:
        return object_arrays(
            _i(self.stamps),
            _i(self.counts),
            np.asarray(self.ints, dtype=np.int64),
            np.asarray(self.vals, dtype=np.float64),
        )


def object_arrays(
    stamps: np.ndarray, counts: np.ndarray, ints: np.ndarray, vals: np.ndarray
) -> ObjectArrays:
    """Per message its stamp and object count; per object `ints` (id, classification) and
    `vals` (x, y, the quaternion, the twist's linear x, y, z, box length and width)."""
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    ints = ints.reshape(-1, 2)
    a = vals.reshape(-1, 11)
    rows = {
        "track_id": ints[:, 0],
        "classification": ints[:, 1],
        "x_m": a[:, 0],
        "y_m": a[:, 1],
        "yaw_rad": yaw_from_quaternion(a[:, 2], a[:, 3], a[:, 4], a[:, 5]),
        "speed_mps": _norm(a[:, 6:9]),
        "length_m": a[:, 9],
        "width_m": a[:, 10],
    }
    return ObjectArrays(stamps, starts[: len(counts)], counts, rows)


@dataclass
class LightClaimAcc:
    """audit_msgs/TrafficLightClaim (also the ground-truth light stream)."""

    stamps: list[int] = field(default_factory=list)
    has_light: list[bool] = field(default_factory=list)
    light_id: list[int] = field(default_factory=list)
    state: list[str] = field(default_factory=list)
    confidence: list[float] = field(default_factory=list)

    def add(self, msg: Any, receive_ns: int) -> None:
        has = bool(msg.has_light)
        self.has_light.append(has)
        self.light_id.append(int(msg.light_id) if has else 0)
        self.state.append(LightState.from_msg(int(msg.state)).value)
        self.confidence.append(float(msg.confidence))
        self.stamps.append(stamp_ns(msg, receive_ns))

    def __len__(self) -> int:
        return len(self.stamps)

    def columns(self) -> dict[str, np.ndarray]:
        return {
            "stamp_ns": _i(self.stamps),
            "has_light": np.asarray(self.has_light, dtype=bool),
            "light_id": _i(self.light_id),
            "state": np.asarray(self.state, dtype=object),
            "confidence": _f(self.confidence),
        }


def light_claim_columns(
    stamps: np.ndarray, has: np.ndarray, light_id: np.ndarray, state: np.ndarray, conf: np.ndarray
) -> dict[str, np.ndarray]:
    """`LightClaimAcc.columns` from the raw fields of many messages (`state`: message codes)."""
    has = has != 0
    codes, inverse = np.unique(state, return_inverse=True)
    names = np.asarray([LightState.from_msg(int(c)).value for c in codes], dtype=object)
    return {
        "stamp_ns": stamps,
        "has_light": has,
        "light_id": np.where(has, light_id, 0).astype(np.int64),
        "state": names[inverse.reshape(-1)] if len(codes) else np.zeros(0, dtype=object),
        "confidence": conf.astype(np.float64),
    }


@dataclass
class LightInfoAcc:
    """CarlaTrafficLightInfoList (latched): lights by id, a later message overriding."""

    lights: dict[int, tuple[float, ...]] = field(default_factory=dict)
    n: int = 0

    def add(self, msg: Any, receive_ns: int) -> None:
        for light in msg.traffic_lights:
            p = light.transform.position
            q = light.transform.orientation
            c = light.trigger_volume.center
            s = light.trigger_volume.size
            self.lights[int(light.id)] = (p.x, p.y, q.x, q.y, q.z, q.w, c.x, c.y, s.x, s.y)
        self.n += 1

    def __len__(self) -> int:
        return self.n


@dataclass
class JunctionAcc:
    """audit_msgs/JunctionArray (latched): the last message wins."""

    junctions: list[tuple[int, bool, np.ndarray]] = field(default_factory=list)
    n: int = 0

    def add(self, msg: Any, receive_ns: int) -> None:
        self.junctions = [
            (
                int(j.id),
                bool(j.signalized),
                np.asarray([(pt.x, pt.y) for pt in j.polygon.points], dtype=np.float64).reshape(
                    -1, 2
                ),
            )
            for j in msg.junctions
        ]
        self.n += 1

    def __len__(self) -> int:
        return self.n


@dataclass
class EgoInfoAcc:
    """CarlaEgoVehicleInfo (latched): only the id matters."""

    ego_id: int | None = None
    n: int = 0

    def add(self, msg: Any, receive_ns: int) -> None:
        self.ego_id = int(msg.id)
        self.n += 1

    def __len__(self) -> int:
        return self.n


@dataclass
class StatusAcc:
    """CarlaTrafficLightStatusList (sparse, on change): per message the state of each light."""

    stamps: list[int] = field(default_factory=list)
    states: list[dict[int, str]] = field(default_factory=list)

    def add(self, msg: Any, receive_ns: int) -> None:
        self.states.append({int(s.id): _state_name(int(s.state)) for s in msg.traffic_lights})
        self.stamps.append(stamp_ns(msg, receive_ns))

    def __len__(self) -> int:
        return len(self.stamps)


_STATE_NAMES: dict[int, str] = {}


def _state_name(code: int) -> str:
    """`LightState.from_msg(code).value`, remembered (a status list names every light)."""
    name = _STATE_NAMES.get(code)
    if name is None:
        name = LightState.from_msg(code).value
        if len(_STATE_NAMES) < 1024:  # a hostile definition's codes stay unremembered
            _STATE_NAMES[code] = name
    return name


RAW_ENCODINGS = ("bgr8", "bgra8", "rgb8")


@dataclass
class ImageAcc:
    """sensor_msgs/Image (bgr8, bgra8, rgb8) or CompressedImage (jpeg, png): raw payloads."""

    compressed: bool
    stamps: list[int] = field(default_factory=list)
    payloads: list[bytes] = field(default_factory=list)
    encoding: str = ""
    width: int = 0
    height: int = 0
    skipped: int = 0  # messages of another encoding or size than the first
    refused: int = 0  # images without pixels or over the size limits (image_header)
    refused_why: str = ""  # the first refused image's size, said in the log's warnings

    def add(self, msg: Any, receive_ns: int) -> None:
        if self.compressed:
            self.add_compressed(bytes(msg.data), str(msg.format), stamp_ns(msg, receive_ns))
            return
        enc = str(msg.encoding).lower()
        if enc not in RAW_ENCODINGS:
            raise ValueError(f"image encoding {enc!r} not supported ({', '.join(RAW_ENCODINGS)})")
        size = (int(msg.width), int(msg.height))
        self._keep(bytes(msg.data), enc, size, stamp_ns(msg, receive_ns), image_size_error(*size))

    def add_compressed(self, data: bytes, fmt: str, stamp: int) -> None:
        """A CompressedImage's payload, its `format` and its stamp (header or receive time)."""
        enc = "png" if "png" in fmt.lower() else "jpeg"
        declared = header_size(data)
        # only a PNG or JPEG whose header is read reaches the decoder (which takes any
        # format it knows by its content, with sizes no one checked)
        refused = image_size_error(*declared) if declared != (0, 0) else "no PNG or JPEG header"
        # a compressed image's size is its first decoded one's
        self._keep(data, enc, (0, 0), stamp, refused)

    def _keep(self, data: bytes, enc: str, size: tuple[int, int], stamp: int, refused: str) -> None:
        if refused:  # refused by its size, before anything is allocated or decoded for it
            self.refused += 1
            self.refused_why = self.refused_why or refused
            return
        if not self.payloads:
            self.encoding = enc
            self.width, self.height = size
        elif enc != self.encoding or (not self.compressed and size != (self.width, self.height)):
            self.skipped += 1
            return
        self.payloads.append(data)
        self.stamps.append(stamp)

    def __len__(self) -> int:
        return len(self.stamps)
