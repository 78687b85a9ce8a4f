"""Small contract-conforming bags for tests, written with rosbags' own writers.

`write_bag(path, spec, form)` writes one log in any container form the auditor reads:
``"ros1"`` (a `.bag`), ``"rosbag2"`` / ``"rosbag2-mcap"`` (a rosbag2 folder, sqlite3 or mcap
storage), ``"mcap"`` and ``"db3"`` (a bare storage file). Every message is built from the
typestore's field definitions, so a test sets only the fields it cares about and the rest
get ROS defaults (zeros, empty strings, empty arrays).
"""

from __future__ import annotations

import math
import shutil
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys.store import Typestore

from audit.ingest.tables import DEFAULT_TOPICS, Role
from audit.ingest.typestore import make_typestore

FORMS = ("ros1", "rosbag2", "rosbag2-mcap", "mcap", "db3")
FRAME_PERIOD_NS = 100_000_000  # 10 Hz
START_NS = 1_700_000_000_000_000_000

# (x_m, y_m, yaw_rad, speed_mps) of the ego at frame i.
EgoPath = Callable[[int], tuple[float, float, float, float]]


def straight_path(speed_mps: float = 5.0, yaw_rad: float = 0.0) -> EgoPath:
    def pose(i: int) -> tuple[float, float, float, float]:
        d = speed_mps * i * FRAME_PERIOD_NS / 1e9
        return d * math.cos(yaw_rad), d * math.sin(yaw_rad), yaw_rad, speed_mps

    return pose


@dataclass(frozen=True)
class ObjectSpec:
    """A road user moving at constant velocity from (x0, y0); visible in every frame."""

    track_id: int
    classification: int = 6  # CAR
    x0_m: float = 20.0
    y0_m: float = 3.5
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    length_m: float = 4.5
    width_m: float = 1.8

    def at(self, i: int) -> tuple[float, float]:
        t_s = i * FRAME_PERIOD_NS / 1e9
        return self.x0_m + self.vx_mps * t_s, self.y0_m + self.vy_mps * t_s


@dataclass(frozen=True)
class LightSpec:
    """A traffic light: its pose and a trigger volume relative to it (CarlaTrafficLightInfo)."""

    light_id: int
    x_m: float
    y_m: float
    yaw_rad: float = 0.0
    trigger_dx_m: float = -5.0  # trigger_volume.center, in the light's frame
    trigger_dy_m: float = 0.0
    trigger_length_m: float = 10.0  # trigger_volume.size.x
    trigger_width_m: float = 4.0


@dataclass(frozen=True)
class JunctionSpec:
    junction_id: int
    polygon: tuple[tuple[float, float], ...]
    signalized: bool = True


@dataclass(frozen=True)
class BagSpec:
    frames: int = 20
    ego_path: EgoPath = field(default_factory=straight_path)
    ego_id: int | None = 99  # None: no vehicle_info; else the ego is also listed in objects
    objects: tuple[ObjectSpec, ...] = ()
    # claim topic -> one (has_light, light_id, state code) per frame (None: no message)
    light_claims: Mapping[str, Sequence[tuple[bool, int, int] | None]] = field(default_factory=dict)
    lights: tuple[LightSpec, ...] = ()
    junctions: tuple[JunctionSpec, ...] | None = None  # None: no junction topic
    camera: str | None = None  # "jpeg"/"png" (CompressedImage) or "bgr8"/"rgb8"/"bgra8" (Image)
    image_size: tuple[int, int] = (32, 24)  # width, height
    image_declared: tuple[int, int] | None = None  # a raw Image's width, height (None: as drawn)
    image_data: Callable[[int], bytes] | None = None  # frame -> compressed payload (None: JPEG)
    status: Mapping[int, Mapping[int, int]] = field(default_factory=dict)  # frame -> {id: st}
    objects_offset_ns: int = 0  # shift of the object stamps against the odometry clock
    objects_every: int = 1  # write objects every n-th frame
    topics: Mapping[Role, str] = field(default_factory=lambda: dict(DEFAULT_TOPICS))
    # the stamp of frame i (None: START_NS + i * FRAME_PERIOD_NS); hostile clocks jump or repeat
    stamp_ns: Callable[[int], int] | None = None
    # topics written as given (ROS1 only): their own definition text, raw message bytes
    raw_topics: tuple[RawTopic, ...] = ()


@dataclass(frozen=True)
class RawTopic:
    """A topic whose definition and message bytes are the test's, not a typestore's: one
    connection per entry of `msgdefs` (ROS1 .msg text), each with every payload."""

    topic: str
    msgtype: str  # pkg/msg/Name
    msgdefs: tuple[str, ...]
    payloads: tuple[bytes, ...]


def build(store: Typestore, typename: str, **values: Any) -> Any:
    """A message of `typename` with `values` set and every other field at its ROS default."""
    cls = store.types[typename]
    _, fields = store.fielddefs[typename]
    kwargs: dict[str, Any] = {}
    for name, desc in fields:
        kwargs[name] = values[name] if name in values else _default(store, desc)
    return cls(**kwargs)


def _default(store: Typestore, desc: Any) -> Any:
    nodetype, rest = int(desc[0]), desc[1]
    if nodetype == 1:  # BASE
        base = rest[0]
        if base == "string":
            return ""
        if base == "bool":
            return False
        if base.startswith("float"):
            return 0.0
        return 0
    if nodetype == 2:  # NAME
        return build(store, rest)
    sub, count = rest
    if int(sub[0]) == 1 and sub[1][0] not in ("string", "bool"):
        dtype = np.dtype(sub[1][0].replace("char", "uint8").replace("byte", "uint8"))
        return np.zeros(count if int(nodetype) == 3 else 0, dtype=dtype)
    return [_default(store, sub) for _ in range(count if int(nodetype) == 3 else 0)]


def _stamp(store: Typestore, ns: int) -> Any:
    return build(store, "builtin_interfaces/msg/Time", sec=ns // 10**9, nanosec=ns % 10**9)


def _header(store: Typestore, ns: int, frame_id: str = "map") -> Any:
    return build(store, "std_msgs/msg/Header", stamp=_stamp(store, ns), frame_id=frame_id)


def _quat(store: Typestore, yaw_rad: float) -> Any:
    return build(
        store,
        "geometry_msgs/msg/Quaternion",
        z=math.sin(yaw_rad / 2),
        w=math.cos(yaw_rad / 2),
    )


def _pose(store: Typestore, x: float, y: float, yaw: float) -> Any:
    pos = build(store, "geometry_msgs/msg/Point", x=x, y=y)
    return build(store, "geometry_msgs/msg/Pose", position=pos, orientation=_quat(store, yaw))


def _vec(store: Typestore, x: float, y: float, z: float = 0.0) -> Any:
    return build(store, "geometry_msgs/msg/Vector3", x=x, y=y, z=z)


def odometry(store: Typestore, ns: int, x: float, y: float, yaw: float, speed: float) -> Any:
    pose = build(store, "geometry_msgs/msg/PoseWithCovariance", pose=_pose(store, x, y, yaw))
    twist = build(
        store,
        "geometry_msgs/msg/TwistWithCovariance",
        twist=build(store, "geometry_msgs/msg/Twist", linear=_vec(store, speed, 0.0)),
    )
    return build(
        store,
        "nav_msgs/msg/Odometry",
        header=_header(store, ns),
        child_frame_id="ego_vehicle",
        pose=pose,
        twist=twist,
    )


def object_msg(
    store: Typestore,
    ns: int,
    track_id: int,
    cls: int,
    x: float,
    y: float,
    yaw: float,
    vx: float,
    vy: float,
    length: float,
    width: float,
) -> Any:
    shape = build(
        store,
        "shape_msgs/msg/SolidPrimitive",
        type=1,
        dimensions=np.array([length, width, 1.6], dtype=np.float64),
    )
    twist = build(store, "geometry_msgs/msg/Twist", linear=_vec(store, vx, vy))
    return build(
        store,
        "derived_object_msgs/msg/Object",
        header=_header(store, ns),
        id=track_id,
        detection_level=1,
        object_classified=True,
        pose=_pose(store, x, y, yaw),
        twist=twist,
        shape=shape,
        classification=cls,
        classification_certainty=255,
    )


def object_array(store: Typestore, ns: int, objects: Sequence[Any]) -> Any:
    return build(
        store, "derived_object_msgs/msg/ObjectArray", header=_header(store, ns), objects=objects
    )


def _messages(store: Typestore, spec: BagSpec) -> list[tuple[str, str, int, Any]]:
    """(topic, msgtype, receive_ns, message) for the whole log, in time order."""
    topics = spec.topics
    out: list[tuple[str, str, int, Any]] = []
    first = START_NS - 1_000_000  # latched topics arrive just before the first frame
    if spec.ego_id is not None:
        info = build(
            store, "carla_msgs/msg/CarlaEgoVehicleInfo", id=spec.ego_id, rolename="ego_vehicle"
        )
        out.append((topics[Role.EGO_INFO], "carla_msgs/msg/CarlaEgoVehicleInfo", first, info))
    if spec.lights:
        out.append((topics[Role.LIGHT_INFO], *_light_info(store, spec.lights, first)))
    if spec.junctions is not None:
        out.append((topics[Role.JUNCTIONS], *_junctions(store, spec.junctions, first)))
    for i in range(spec.frames):
        ns = START_NS + i * FRAME_PERIOD_NS if spec.stamp_ns is None else spec.stamp_ns(i)
        x, y, yaw, speed = spec.ego_path(i)
        out.append(
            (
                topics[Role.EGO_ODOMETRY],
                "nav_msgs/msg/Odometry",
                ns,
                odometry(store, ns, x, y, yaw, speed),
            )
        )
        if (spec.objects or spec.ego_id is not None) and i % spec.objects_every == 0:
            ons = ns + spec.objects_offset_ns
            objs = [
                object_msg(
                    store,
                    ons,
                    o.track_id,
                    o.classification,
                    *o.at(i),
                    math.atan2(o.vy_mps, o.vx_mps) if (o.vx_mps or o.vy_mps) else 0.0,
                    o.vx_mps,
                    o.vy_mps,
                    o.length_m,
                    o.width_m,
                )
                for o in spec.objects
            ]
            if spec.ego_id is not None:
                objs.insert(
                    0, object_msg(store, ons, spec.ego_id, 6, x, y, yaw, speed, 0.0, 4.5, 1.8)
                )
            msg = object_array(store, ons, objs)
            out.append((topics[Role.OBJECTS], "derived_object_msgs/msg/ObjectArray", ons, msg))
        for topic, claims in spec.light_claims.items():
            claim = claims[i] if i < len(claims) else None
            if claim is not None:
                out.append((topic, *_claim(store, ns, *claim)))
        if i in spec.status:
            out.append((topics[Role.LIGHT_STATUS], *_status(store, spec.status[i], ns)))
        if spec.camera is not None:
            out.append(_camera(store, spec, ns, i))
    out.sort(key=lambda m: m[2])
    return out


def _light_info(store: Typestore, lights: Sequence[LightSpec], ns: int) -> tuple[str, int, Any]:
    items = [
        build(
            store,
            "carla_msgs/msg/CarlaTrafficLightInfo",
            id=light.light_id,
            transform=_pose(store, light.x_m, light.y_m, light.yaw_rad),
            trigger_volume=build(
                store,
                "carla_msgs/msg/CarlaBoundingBox",
                center=_vec(store, light.trigger_dx_m, light.trigger_dy_m),
                size=_vec(store, light.trigger_length_m, light.trigger_width_m, 2.0),
            ),
        )
        for light in lights
    ]
    msgtype = "carla_msgs/msg/CarlaTrafficLightInfoList"
    return msgtype, ns, build(store, msgtype, traffic_lights=items)


def _junctions(
    store: Typestore, junctions: Sequence[JunctionSpec], ns: int
) -> tuple[str, int, Any]:
    items = [
        build(
            store,
            "audit_msgs/msg/Junction",
            id=j.junction_id,
            signalized=j.signalized,
            polygon=build(
                store,
                "geometry_msgs/msg/Polygon",
                points=[build(store, "geometry_msgs/msg/Point32", x=x, y=y) for x, y in j.polygon],
            ),
        )
        for j in junctions
    ]
    msgtype = "audit_msgs/msg/JunctionArray"
    return msgtype, ns, build(store, msgtype, header=_header(store, ns), junctions=items)


def _claim(
    store: Typestore, ns: int, has_light: bool, light_id: int, state: int
) -> tuple[str, int, Any]:
    msgtype = "audit_msgs/msg/TrafficLightClaim"
    msg = build(
        store,
        msgtype,
        header=_header(store, ns),
        has_light=has_light,
        light_id=light_id,
        state=state,
        confidence=1.0,
    )
    return msgtype, ns, msg


def _status(store: Typestore, states: Mapping[int, int], ns: int) -> tuple[str, int, Any]:
    items = [
        build(store, "carla_msgs/msg/CarlaTrafficLightStatus", id=k, state=v)
        for k, v in states.items()
    ]
    msgtype = "carla_msgs/msg/CarlaTrafficLightStatusList"
    return msgtype, ns, build(store, msgtype, traffic_lights=items)


def frame_image(width: int, height: int, i: int) -> np.ndarray:
    """A BGR picture that changes with the frame (so frames can be told apart)."""
    img = np.zeros((height, width, 3), dtype=np.uint8)
    img[..., 0] = (i * 7) % 256
    img[..., 2] = 200
    return img


def _camera(store: Typestore, spec: BagSpec, ns: int, i: int) -> tuple[str, str, int, Any]:
    import cv2

    width, height = spec.image_size
    bgr = frame_image(width, height, i)
    if spec.camera in ("jpeg", "png"):
        if spec.image_data is not None:
            data = spec.image_data(i)
        else:
            ok, buf = cv2.imencode(f".{spec.camera.replace('jpeg', 'jpg')}", bgr)
            assert ok
            data = buf.tobytes()
        msgtype = "sensor_msgs/msg/CompressedImage"
        msg = build(
            store,
            msgtype,
            header=_header(store, ns, "cam"),
            format=spec.camera,
            data=np.frombuffer(data, dtype=np.uint8),
        )
        return spec.topics[Role.CAMERA_COMPRESSED], msgtype, ns, msg
    enc = spec.camera or "bgr8"
    if enc == "rgb8":
        pix = bgr[..., ::-1]
    elif enc == "bgra8":
        pix = np.concatenate([bgr, np.full((height, width, 1), 255, np.uint8)], axis=2)
    else:
        pix = bgr
    pix = np.ascontiguousarray(pix)
    msgtype = "sensor_msgs/msg/Image"
    msg = build(
        store,
        msgtype,
        header=_header(store, ns, "cam"),
        height=height if spec.image_declared is None else spec.image_declared[1],
        width=width if spec.image_declared is None else spec.image_declared[0],
        encoding=enc,
        step=pix.shape[1] * pix.shape[2],
        data=np.frombuffer(pix.tobytes(), dtype=np.uint8),
    )
    return spec.topics[Role.CAMERA], msgtype, ns, msg


def write_bag(path: str | Path, spec: BagSpec, form: str = "ros1") -> Path:
    """Write `spec` as `form` at `path` (suffix added when missing); returns the log's path."""
    if form not in FORMS:
        raise ValueError(f"unknown form {form!r}; forms: {', '.join(FORMS)}")
    path = Path(path)
    ros1 = form == "ros1"
    store = make_typestore(ros1)
    messages = _messages(store, spec)
    if ros1:
        out = path if path.suffix == ".bag" else path.with_suffix(".bag")
        _write_ros1(out, store, messages, spec.raw_topics)
        return out
    plugin = StoragePlugin.MCAP if form in ("rosbag2-mcap", "mcap") else StoragePlugin.SQLITE3
    if form.startswith("rosbag2"):
        _write_ros2(path, store, messages, plugin)
        return path
    suffix = ".mcap" if form == "mcap" else ".db3"
    out = path if path.suffix == suffix else path.with_suffix(suffix)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        folder = Path(tmp) / "bag"
        _write_ros2(folder, store, messages, plugin)
        data = next(folder.glob(f"*{suffix}"))
        shutil.move(data, out)
    return out


def _write_ros1(
    path: Path,
    store: Typestore,
    messages: list[tuple[str, str, int, Any]],
    raw_topics: Sequence[RawTopic] = (),
) -> None:
    with Writer1(path) as writer:
        conns: dict[str, Any] = {}
        for topic, msgtype, ns, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], ns, store.serialize_ros1(msg, msgtype))
        for raw in raw_topics:
            for k, msgdef in enumerate(raw.msgdefs):
                conn = writer.add_connection(
                    raw.topic, raw.msgtype, msgdef=msgdef, md5sum="0" * 32, callerid=f"/w{k}"
                )
                for i, payload in enumerate(raw.payloads):
                    writer.write(conn, START_NS + i * FRAME_PERIOD_NS, payload)


def _write_ros2(
    path: Path, store: Typestore, messages: list[tuple[str, str, int, Any]], plugin: StoragePlugin
) -> None:
    with Writer2(path, version=9, storage_plugin=plugin) as writer:
        conns: dict[str, Any] = {}
        for topic, msgtype, ns, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], ns, store.serialize_cdr(msg, msgtype))
