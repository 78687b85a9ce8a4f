"""Bag writing for the simulator: plain records in, ROS1 `.bag` or bare ROS2 `.mcap` out.

The simulator (`audit/sim/`) never sees a rosbags object: it opens a `BagWriter`, declares
topics with a `Kind`, and hands over the frozen records defined here. Message definitions are
embedded (ROS1 connection headers, MCAP schemas), so any tool decodes the bag without the
project's `.msg` files.

Containers:
- `.bag`: ROS1, written with the Noetic typestore (a ROS2 store writes wrong md5 sums);
  lz4-compressed chunks by default (object arrays repeat a lot and shrink several-fold).
- `.mcap`: a bare MCAP file (ROS2 Humble CDR). rosbags writes rosbag2 *folders*; we write the
  folder next to the target and move its single `.mcap` out, because the log contract treats
  bare `.mcap` files as first-class and they are one file to copy. `rosbags` AnyReader and the
  `mcap` package both open it. Chunks are zstd-compressed by default.

Everything is written under a temporary name and renamed at the end: an error (or an
exception inside the `with` block) never leaves a half-written bag at the target path.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2 import Writer as Writer2

from audit.errors import SimulationError
from audit.ingest.typestore import make_typestore


class Kind(StrEnum):
    """What a topic carries: one record type each, one message type each."""

    ODOMETRY = "nav_msgs/msg/Odometry"
    VEHICLE_INFO = "carla_msgs/msg/CarlaEgoVehicleInfo"
    OBJECTS = "derived_object_msgs/msg/ObjectArray"
    LIGHT_INFO = "carla_msgs/msg/CarlaTrafficLightInfoList"
    LIGHT_STATUS = "carla_msgs/msg/CarlaTrafficLightStatusList"
    JUNCTIONS = "audit_msgs/msg/JunctionArray"
    LIGHT_CLAIM = "audit_msgs/msg/TrafficLightClaim"
    COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
    CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
    TF = "tf2_msgs/msg/TFMessage"


# ---- plain records (map frame, metres, radians, nanoseconds) ----


@dataclass(frozen=True)
class OdometryRecord:
    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float  # twist.linear is written in the map frame (CARLA bridge habit)
    z_m: float = 0.0
    frame_id: str = "map"
    child_frame_id: str = "ego_vehicle"


@dataclass(frozen=True)
class VehicleInfoRecord:
    id: int
    type: str
    rolename: str = "ego_vehicle"
    mass_kg: float = 1500.0


@dataclass(frozen=True)
class ObjectRecord:
    id: int
    classification: int  # derived_object_msgs Object.CLASSIFICATION_* code
    x_m: float  # centre of the box
    y_m: float
    yaw_rad: float
    speed_mps: float  # along yaw
    length_m: float
    width_m: float
    height_m: float
    z_m: float = 0.0


@dataclass(frozen=True)
class ObjectsRecord:
    objects: tuple[ObjectRecord, ...]
    frame_id: str = "map"


@dataclass(frozen=True)
class LightInfo:
    id: int
    x_m: float  # pose of the light head, map frame
    y_m: float
    z_m: float
    yaw_rad: float
    trigger_center: tuple[float, float, float]  # relative to the light's pose
    trigger_size: tuple[float, float, float]  # full extents x, y, z in the light's frame


@dataclass(frozen=True)
class LightInfoRecord:
    lights: tuple[LightInfo, ...]


@dataclass(frozen=True)
class LightStatusRecord:
    states: tuple[tuple[int, int], ...]  # (light id, CarlaTrafficLightStatus state code)


@dataclass(frozen=True)
class JunctionInfo:
    id: int
    signalized: bool
    polygon: tuple[tuple[float, float], ...]  # map frame


@dataclass(frozen=True)
class JunctionsRecord:
    junctions: tuple[JunctionInfo, ...]
    frame_id: str = "map"


@dataclass(frozen=True)
class LightClaimRecord:
    has_light: bool
    light_id: int
    state: int  # TrafficLightClaim state code (RED=0 YELLOW=1 GREEN=2 OFF=3 UNKNOWN=4)
    confidence: float = 1.0
    frame_id: str = "ego_vehicle"


@dataclass(frozen=True)
class CompressedImageRecord:
    data: bytes
    format: str = "jpeg"
    frame_id: str = "ego_vehicle/rgb_front"


@dataclass(frozen=True)
class CameraInfoRecord:
    """A pinhole camera without distortion (`plumb_bob`, D all zero)."""

    width: int
    height: int
    f_px: float
    cx: float
    cy: float
    frame_id: str


@dataclass(frozen=True)
class TransformRecord:
    """`child` in `parent`: a translation and a yaw about z (the surround rig has no pitch)."""

    parent: str
    child: str
    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float


@dataclass(frozen=True)
class TfRecord:
    transforms: tuple[TransformRecord, ...]


Record = (
    OdometryRecord
    | VehicleInfoRecord
    | ObjectsRecord
    | LightInfoRecord
    | LightStatusRecord
    | JunctionsRecord
    | LightClaimRecord
    | CompressedImageRecord
    | CameraInfoRecord
    | TfRecord
)

_RECORD_KIND: dict[type, Kind] = {
    OdometryRecord: Kind.ODOMETRY,
    VehicleInfoRecord: Kind.VEHICLE_INFO,
    ObjectsRecord: Kind.OBJECTS,
    LightInfoRecord: Kind.LIGHT_INFO,
    LightStatusRecord: Kind.LIGHT_STATUS,
    JunctionsRecord: Kind.JUNCTIONS,
    LightClaimRecord: Kind.LIGHT_CLAIM,
    CompressedImageRecord: Kind.COMPRESSED_IMAGE,
    CameraInfoRecord: Kind.CAMERA_INFO,
    TfRecord: Kind.TF,
}

CONTAINERS = (".bag", ".mcap")


@dataclass
class _Topic:
    kind: Kind
    connection: Any


@dataclass
class _Builders:
    """Message constructors of one typestore (ROS1 and ROS2 differ, e.g. SolidPrimitive)."""

    store: Any
    ros1: bool
    t: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = self.store.types

    def cls(self, name: str) -> Any:
        return self.t[name]


class BagWriter:
    """Write one bag. Use as a context manager; the bag appears at `path` only on success.

    >>> with BagWriter(Path("x.mcap")) as w:                       # doctest: +SKIP
    ...     w.add_topic("/carla/ego_vehicle/odometry", Kind.ODOMETRY)
    ...     w.write("/carla/ego_vehicle/odometry", 0, OdometryRecord(0.0, 0.0, 0.0, 0.0))
    """

    def __init__(self, path: Path, *, compress: bool = True) -> None:
        self.path = Path(path)
        self.compress = compress
        if self.path.suffix not in CONTAINERS:
            raise SimulationError(
                f"{self.path}: unknown bag container {self.path.suffix!r}; use .bag or .mcap"
            )
        self.ros1 = self.path.suffix == ".bag"
        self._tmp = self.path.with_name(f".{self.path.name}.partial")
        self._writer: Any = None
        self._topics: dict[str, _Topic] = {}
        self._b = _Builders(make_typestore(ros1=self.ros1), self.ros1)

    # ---- lifecycle ----
    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def open(self) -> None:
        parent = self.path.parent
        if not parent.is_dir():
            raise SimulationError(f"{self.path}: output folder {parent} does not exist")
        if not os.access(parent, os.W_OK):
            raise SimulationError(f"{self.path}: output folder {parent} is not writable")
        self._remove_tmp()
        try:
            if self.ros1:
                self._writer = Writer1(self._tmp)
                if self.compress:
                    self._writer.set_compression(Writer1.CompressionFormat.LZ4)
            else:
                self._writer = Writer2(self._tmp, version=9, storage_plugin=StoragePlugin.MCAP)
                if self.compress:
                    # STORAGE mode = zstd-compressed MCAP chunks: still a standard bare .mcap
                    self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            self._writer.open()
        except Exception as err:  # rosbags' WriterError as well as OSError
            self.abort()
            raise SimulationError(f"{self.path}: cannot write bag ({err})") from err

    def close(self) -> None:
        if self._writer is None:
            return
        try:
            self._writer.close()
            self._writer = None
            if self.ros1:
                os.replace(self._tmp, self.path)
            else:
                inner = sorted(self._tmp.glob("*.mcap"))
                if len(inner) != 1:
                    raise SimulationError(f"{self.path}: rosbag2 writer made {len(inner)} files")
                os.replace(inner[0], self.path)
                self._remove_tmp()
        except SimulationError:
            self.abort()
            raise
        except Exception as err:  # rosbags' WriterError as well as OSError
            self.abort()
            raise SimulationError(f"{self.path}: cannot finish bag ({err})") from err

    def abort(self) -> None:
        """Drop everything written so far; the target path is left untouched."""
        if self._writer is not None:
            with contextlib.suppress(Exception):
                self._writer.close()
            self._writer = None
        self._remove_tmp()

    def _remove_tmp(self) -> None:
        if self._tmp.is_dir():
            shutil.rmtree(self._tmp, ignore_errors=True)
        elif self._tmp.exists():
            self._tmp.unlink()

    # ---- topics and messages ----
    def add_topic(self, topic: str, kind: Kind, *, latched: bool = False) -> None:
        if topic in self._topics:
            raise SimulationError(f"{self.path}: topic {topic} declared twice")
        store = self._b.store
        if self.ros1:
            conn = self._writer.add_connection(
                topic, kind.value, typestore=store, latching=1 if latched else None
            )
        else:
            conn = self._writer.add_connection(topic, kind.value, typestore=store)
        self._topics[topic] = _Topic(kind, conn)

    def write(self, topic: str, stamp_ns: int, record: Record) -> None:
        """Write one message; `stamp_ns` is both the header stamp and the receive time."""
        entry = self._topics.get(topic)
        if entry is None:
            raise SimulationError(f"{self.path}: topic {topic} was not declared")
        kind = _RECORD_KIND[type(record)]
        if kind is not entry.kind:
            raise SimulationError(f"{self.path}: topic {topic} carries {entry.kind}, not {kind}")
        msg = _BUILD[kind](self._b, int(stamp_ns), record)
        store = self._b.store
        if self.ros1:
            raw = store.serialize_ros1(msg, kind.value)
        else:
            raw = store.serialize_cdr(msg, kind.value)
        self._writer.write(entry.connection, int(stamp_ns), raw)


# ---- record -> message ----


def _time(b: _Builders, stamp_ns: int) -> Any:
    return b.cls("builtin_interfaces/msg/Time")(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)


def _header(b: _Builders, stamp_ns: int, frame_id: str) -> Any:
    if b.ros1:
        return b.cls("std_msgs/msg/Header")(seq=0, stamp=_time(b, stamp_ns), frame_id=frame_id)
    return b.cls("std_msgs/msg/Header")(stamp=_time(b, stamp_ns), frame_id=frame_id)


def _vec3(b: _Builders, x: float, y: float, z: float) -> Any:
    return b.cls("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))


def _pose(b: _Builders, x: float, y: float, z: float, yaw_rad: float) -> Any:
    point = b.cls("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=float(z))
    quat = b.cls("geometry_msgs/msg/Quaternion")(
        x=0.0, y=0.0, z=math.sin(yaw_rad / 2.0), w=math.cos(yaw_rad / 2.0)
    )
    return b.cls("geometry_msgs/msg/Pose")(position=point, orientation=quat)


def _twist(b: _Builders, yaw_rad: float, speed_mps: float) -> Any:
    return b.cls("geometry_msgs/msg/Twist")(
        linear=_vec3(b, speed_mps * math.cos(yaw_rad), speed_mps * math.sin(yaw_rad), 0.0),
        angular=_vec3(b, 0.0, 0.0, 0.0),
    )


def _polygon(b: _Builders, points: tuple[tuple[float, float], ...]) -> Any:
    p32 = b.cls("geometry_msgs/msg/Point32")
    return b.cls("geometry_msgs/msg/Polygon")(
        points=[p32(x=float(x), y=float(y), z=0.0) for x, y in points]
    )


def _covariance() -> Any:
    return np.zeros(36, dtype=np.float64)


def _odometry(b: _Builders, stamp_ns: int, r: Any) -> Any:
    pwc = b.cls("geometry_msgs/msg/PoseWithCovariance")(
        pose=_pose(b, r.x_m, r.y_m, r.z_m, r.yaw_rad), covariance=_covariance()
    )
    twc = b.cls("geometry_msgs/msg/TwistWithCovariance")(
        twist=_twist(b, r.yaw_rad, r.speed_mps), covariance=_covariance()
    )
    return b.cls("nav_msgs/msg/Odometry")(
        header=_header(b, stamp_ns, r.frame_id),
        child_frame_id=r.child_frame_id,
        pose=pwc,
        twist=twc,
    )


def _vehicle_info(b: _Builders, stamp_ns: int, r: Any) -> Any:
    return b.cls("carla_msgs/msg/CarlaEgoVehicleInfo")(
        id=r.id,
        type=r.type,
        rolename=r.rolename,
        wheels=[],
        max_rpm=0.0,
        moi=0.0,
        damping_rate_full_throttle=0.0,
        damping_rate_zero_throttle_clutch_engaged=0.0,
        damping_rate_zero_throttle_clutch_disengaged=0.0,
        use_gear_autobox=True,
        gear_switch_time=0.0,
        clutch_strength=0.0,
        mass=float(r.mass_kg),
        drag_coefficient=0.0,
        center_of_mass=_vec3(b, 0.0, 0.0, 0.0),
    )


def _solid_box(b: _Builders, length_m: float, width_m: float, height_m: float) -> Any:
    dims = np.array([length_m, width_m, height_m], dtype=np.float64)
    cls = b.cls("shape_msgs/msg/SolidPrimitive")
    if b.ros1:
        return cls(type=1, dimensions=dims)
    return cls(type=1, dimensions=dims, polygon=_polygon(b, ()))


def _objects(b: _Builders, stamp_ns: int, r: Any) -> Any:
    header = _header(b, stamp_ns, r.frame_id)
    obj_cls = b.cls("derived_object_msgs/msg/Object")
    accel = b.cls("geometry_msgs/msg/Accel")(
        linear=_vec3(b, 0.0, 0.0, 0.0), angular=_vec3(b, 0.0, 0.0, 0.0)
    )
    empty_poly = _polygon(b, ())
    objs = [
        obj_cls(
            header=header,
            id=o.id,
            detection_level=1,
            object_classified=True,
            pose=_pose(b, o.x_m, o.y_m, o.z_m, o.yaw_rad),
            twist=_twist(b, o.yaw_rad, o.speed_mps),
            accel=accel,
            polygon=empty_poly,
            shape=_solid_box(b, o.length_m, o.width_m, o.height_m),
            classification=o.classification,
            classification_certainty=255,
            classification_age=0,
        )
        for o in r.objects
    ]
    return b.cls("derived_object_msgs/msg/ObjectArray")(header=header, objects=objs)


def _light_info(b: _Builders, stamp_ns: int, r: Any) -> Any:
    info = b.cls("carla_msgs/msg/CarlaTrafficLightInfo")
    box = b.cls("carla_msgs/msg/CarlaBoundingBox")
    lights = [
        info(
            id=li.id,
            transform=_pose(b, li.x_m, li.y_m, li.z_m, li.yaw_rad),
            trigger_volume=box(
                center=_vec3(b, *li.trigger_center), size=_vec3(b, *li.trigger_size)
            ),
        )
        for li in r.lights
    ]
    return b.cls("carla_msgs/msg/CarlaTrafficLightInfoList")(traffic_lights=lights)


def _light_status(b: _Builders, stamp_ns: int, r: Any) -> Any:
    status = b.cls("carla_msgs/msg/CarlaTrafficLightStatus")
    return b.cls("carla_msgs/msg/CarlaTrafficLightStatusList")(
        traffic_lights=[status(id=i, state=s) for i, s in r.states]
    )


def _junctions(b: _Builders, stamp_ns: int, r: Any) -> Any:
    junction = b.cls("audit_msgs/msg/Junction")
    return b.cls("audit_msgs/msg/JunctionArray")(
        header=_header(b, stamp_ns, r.frame_id),
        junctions=[
            junction(id=j.id, signalized=j.signalized, polygon=_polygon(b, j.polygon))
            for j in r.junctions
        ],
    )


def _light_claim(b: _Builders, stamp_ns: int, r: Any) -> Any:
    return b.cls("audit_msgs/msg/TrafficLightClaim")(
        header=_header(b, stamp_ns, r.frame_id),
        has_light=r.has_light,
        light_id=r.light_id,
        state=r.state,
        confidence=float(r.confidence),
    )


def _compressed(b: _Builders, stamp_ns: int, r: Any) -> Any:
    return b.cls("sensor_msgs/msg/CompressedImage")(
        header=_header(b, stamp_ns, r.frame_id),
        format=r.format,
        data=np.frombuffer(r.data, dtype=np.uint8),
    )


def _camera_info(b: _Builders, stamp_ns: int, r: Any) -> Any:
    k = np.array([r.f_px, 0.0, r.cx, 0.0, r.f_px, r.cy, 0.0, 0.0, 1.0], dtype=np.float64)
    p = np.array([r.f_px, 0.0, r.cx, 0.0, 0.0, r.f_px, r.cy, 0.0, 0.0, 0.0, 1.0, 0.0])
    roi = b.cls("sensor_msgs/msg/RegionOfInterest")(
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    names = ("D", "K", "R", "P") if b.ros1 else ("d", "k", "r", "p")
    arrays = dict(
        zip(
            names,
            (np.zeros(5, dtype=np.float64), k, np.eye(3).ravel(), p.astype(np.float64)),
            strict=True,
        )
    )
    return b.cls("sensor_msgs/msg/CameraInfo")(
        header=_header(b, stamp_ns, r.frame_id),
        height=r.height,
        width=r.width,
        distortion_model="plumb_bob",
        binning_x=0,
        binning_y=0,
        roi=roi,
        **arrays,
    )


def _tf(b: _Builders, stamp_ns: int, r: Any) -> Any:
    stamped = b.cls("geometry_msgs/msg/TransformStamped")
    out = []
    for t in r.transforms:
        rotation = b.cls("geometry_msgs/msg/Quaternion")(
            x=0.0, y=0.0, z=math.sin(t.yaw_rad / 2.0), w=math.cos(t.yaw_rad / 2.0)
        )
        transform = b.cls("geometry_msgs/msg/Transform")(
            translation=_vec3(b, t.x_m, t.y_m, t.z_m), rotation=rotation
        )
        out.append(
            stamped(
                header=_header(b, stamp_ns, t.parent), child_frame_id=t.child, transform=transform
            )
        )
    return b.cls("tf2_msgs/msg/TFMessage")(transforms=out)


_BUILD: dict[Kind, Any] = {
    Kind.ODOMETRY: _odometry,
    Kind.VEHICLE_INFO: _vehicle_info,
    Kind.OBJECTS: _objects,
    Kind.LIGHT_INFO: _light_info,
    Kind.LIGHT_STATUS: _light_status,
    Kind.JUNCTIONS: _junctions,
    Kind.LIGHT_CLAIM: _light_claim,
    Kind.COMPRESSED_IMAGE: _compressed,
    Kind.CAMERA_INFO: _camera_info,
    Kind.TF: _tf,
}
