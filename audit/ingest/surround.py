"""The surround rig of a log: six compressed camera topics, their CameraInfo and /tf_static,
and the bird's-eye ground truth, aligned to the ego's frames (docs/log-contract.md).

`read_surround(path, names, frame_ns)` returns the rig and its JPEG payloads per frame, or a
`SurroundMissing` naming what is absent (a log without the rig loses only the offline objects
stream; the caller warns with that line). Images are decoded lazily, a batch at a time.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from audit.errors import IngestError
from audit.ingest.align import nearest_within
from audit.ingest.container import Container, TopicError
from audit.ingest.formats import open_container

CAMERA_PREFIX = "/carla/ego_vehicle/rgb_surround_"
TF_STATIC_TOPIC = "/tf_static"
BEV_TRUTH_TOPIC = "/ground_truth/bev"
EGO_FRAME = "ego_vehicle"
TOLERANCE_NS = 60_000_000


def image_topic(name: str) -> str:
    return f"{CAMERA_PREFIX}{name}/image/compressed"


def info_topic(name: str) -> str:
    return f"{CAMERA_PREFIX}{name}/camera_info"


@dataclass(frozen=True)
class SurroundCamera:
    name: str
    width: int
    height: int
    f_px: float
    cx: float
    cy: float
    yaw_rad: float  # from /tf_static, counter-clockwise from the ego's heading
    x_m: float
    y_m: float
    z_m: float


@dataclass(frozen=True)
class SurroundMissing:
    why: str


@dataclass(frozen=True)
class SurroundFrames:
    """The frames (indices into the ego table) where every camera has a picture."""

    cameras: tuple[SurroundCamera, ...]
    frames: np.ndarray  # int64
    payloads: tuple[tuple[bytes, ...], ...]  # per frame, one JPEG per camera

    def __len__(self) -> int:
        return len(self.frames)

    def images(self, rows: Sequence[int] | np.ndarray) -> np.ndarray:
        """uint8 BGR (len(rows), cameras, h, w, 3) of the given rows (not frame numbers)."""
        cam0 = self.cameras[0]
        out = np.zeros((len(rows), len(self.cameras), cam0.height, cam0.width, 3), np.uint8)
        for i, r in enumerate(rows):
            for j, data in enumerate(self.payloads[int(r)]):
                img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
                if img is None:
                    raise IngestError(
                        f"surround camera {self.cameras[j].name}: frame {int(self.frames[r])}: "
                        "image cannot be decoded"
                    )
                if img.shape[:2] != (cam0.height, cam0.width):
                    img = cv2.resize(img, (cam0.width, cam0.height), interpolation=cv2.INTER_AREA)
                out[i, j] = img
        return out

    def iter_batches(self, batch: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """(frame numbers, images) a batch at a time."""
        for start in range(0, len(self.frames), batch):
            rows = np.arange(start, min(start + batch, len(self.frames)))
            yield self.frames[rows], self.images(rows)


def _field(msg: Any, ros1_name: str) -> Any:
    """A field ROS1 spells in capitals (CameraInfo K) and ROS2 in lower case (k)."""
    return getattr(msg, ros1_name) if hasattr(msg, ros1_name) else getattr(msg, ros1_name.lower())


def _first(container: Container, topic: str) -> Any:
    for _ns, _type, decode, raw in container.messages(topic):
        return decode(raw)
    return None


def _extrinsics(
    container: Container, channels: Any
) -> dict[str, tuple[float, float, float, float]]:
    """child frame -> (x, y, z, yaw) in the ego frame, from every /tf_static message."""
    out: dict[str, tuple[float, float, float, float]] = {}
    if TF_STATIC_TOPIC not in channels:
        return out
    for _ns, _type, decode, raw in container.messages(TF_STATIC_TOPIC):
        for t in decode(raw).transforms:
            if t.header.frame_id != EGO_FRAME:
                continue
            q, p = t.transform.rotation, t.transform.translation
            yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
            out[t.child_frame_id] = (p.x, p.y, p.z, yaw)
    return out


def missing_rig(path: Path, names: Sequence[str]) -> str:
    """'' when the log has every camera's image and CameraInfo topic, else what is missing
    (read from the log's index alone)."""
    container = open_container(Path(path))
    try:
        channels = container.channels()
    finally:
        container.close()
    missing = [t for n in names for t in (image_topic(n), info_topic(n)) if t not in channels]
    if not missing:
        return ""
    more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
    return f"no surround camera topic {missing[0]}{more}"


def read_surround(
    path: Path, names: Sequence[str], frame_ns: np.ndarray, tolerance_ns: int = TOLERANCE_NS
) -> SurroundFrames | SurroundMissing:
    """The rig `names` (camera names, in the model's order) of the log at `path`."""
    container = open_container(Path(path))
    try:
        return _read(container, names, frame_ns, tolerance_ns)
    except TopicError as err:
        return SurroundMissing(f"surround cameras: {err}")
    finally:
        container.close()


def _read(
    container: Container, names: Sequence[str], frame_ns: np.ndarray, tolerance_ns: int
) -> SurroundFrames | SurroundMissing:
    channels = container.channels()
    missing = [image_topic(n) for n in names if image_topic(n) not in channels]
    missing += [info_topic(n) for n in names if info_topic(n) not in channels]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        return SurroundMissing(f"no surround camera topic {missing[0]}{more}")
    tf = _extrinsics(container, channels)
    cameras: list[SurroundCamera] = []
    for n in names:
        info = _first(container, info_topic(n))
        if info is None:
            return SurroundMissing(f"topic {info_topic(n)}: no CameraInfo message")
        k = np.asarray(_field(info, "K"), dtype=np.float64)
        frame_id = info.header.frame_id
        if frame_id not in tf:
            return SurroundMissing(
                f"camera {n}: frame {frame_id!r} has no transform from {EGO_FRAME} "
                f"in {TF_STATIC_TOPIC}"
            )
        x, y, z, yaw = tf[frame_id]
        cameras.append(
            SurroundCamera(
                n,
                int(info.width),
                int(info.height),
                float(k[0]),
                float(k[2]),
                float(k[5]),
                yaw,
                x,
                y,
                z,
            )
        )
    per_cam: list[tuple[np.ndarray, list[bytes]]] = []
    for n in names:
        stamps, data = [], []
        for _ns, _type, decode, raw in container.messages(image_topic(n)):
            msg = decode(raw)
            stamps.append(int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec))
            data.append(bytes(np.asarray(msg.data, dtype=np.uint8)))
        per_cam.append((np.asarray(stamps, dtype=np.int64), data))
    choice = np.stack([nearest_within(frame_ns, s, tolerance_ns) for s, _ in per_cam])
    ok = (choice >= 0).all(axis=0)
    frames = np.flatnonzero(ok).astype(np.int64)
    payloads = tuple(tuple(per_cam[j][1][choice[j, f]] for j in range(len(names))) for f in frames)
    if not len(frames):
        return SurroundMissing("surround cameras: no frame where every camera has a picture")
    return SurroundFrames(tuple(cameras), frames, payloads)


def read_bev_truth(path: Path) -> tuple[np.ndarray, list[bytes]]:
    """(header stamps, PNG payloads) of /ground_truth/bev; empty where the log has none."""
    container = open_container(Path(path))
    try:
        if BEV_TRUTH_TOPIC not in container.channels():
            return np.zeros(0, dtype=np.int64), []
        stamps, data = [], []
        for _ns, _type, decode, raw in container.messages(BEV_TRUTH_TOPIC):
            msg = decode(raw)
            stamps.append(int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec))
            data.append(bytes(np.asarray(msg.data, dtype=np.uint8)))
    except TopicError as err:
        raise IngestError(f"{path}: topic {BEV_TRUTH_TOPIC}: {err}") from err
    finally:
        container.close()
    return np.asarray(stamps, dtype=np.int64), data


def decode_grid(data: bytes) -> np.ndarray:
    grid = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if grid is None or grid.ndim != 2:
        raise IngestError(f"{BEV_TRUTH_TOPIC}: a grid is not a single-channel png")
    out: np.ndarray = grid
    return out
