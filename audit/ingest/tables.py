"""What ingest hands out: plain pandas tables keyed to the ego odometry clock.

No rosbags object ever leaves `audit/ingest/`. Every table below has the exact columns listed
(dtype in brackets); `frame` is the 0-based index of the ego odometry message and every other
stream is aligned to it (nearest message within the tolerance; latched and sparse topics
carried forward). Units: metres, seconds, radians; map frame, x east, y north, yaw
counter-clockwise from x. Time is integer nanoseconds.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
import pandas as pd


class Role(StrEnum):
    """Evidence, claim and ground-truth roles of the log contract (docs/log-contract.md)."""

    EGO_ODOMETRY = "ego_odometry"
    EGO_INFO = "ego_info"
    OBJECTS = "objects"
    CAMERA = "camera"
    CAMERA_COMPRESSED = "camera_compressed"
    LIGHT_INFO = "traffic_light_info"
    JUNCTIONS = "junctions"
    LABEL_LIGHT = "label_traffic_light"
    PERCEPTION_LIGHT = "perception_traffic_light"
    LABEL_OBJECTS = "label_objects"
    PERCEPTION_OBJECTS = "perception_objects"
    TRUTH_LIGHT = "ground_truth_traffic_light"
    TRUTH_OBJECTS = "ground_truth_objects"
    LIGHT_STATUS = "traffic_light_status"


DEFAULT_TOPICS: dict[Role, str] = {
    Role.EGO_ODOMETRY: "/carla/ego_vehicle/odometry",
    Role.EGO_INFO: "/carla/ego_vehicle/vehicle_info",
    Role.OBJECTS: "/carla/objects",
    Role.CAMERA: "/carla/ego_vehicle/rgb_front/image",
    Role.CAMERA_COMPRESSED: "/carla/ego_vehicle/rgb_front/image/compressed",
    Role.LIGHT_INFO: "/carla/traffic_lights/info",
    Role.JUNCTIONS: "/map/junctions",
    Role.LABEL_LIGHT: "/labels/traffic_light",
    Role.PERCEPTION_LIGHT: "/perception/traffic_light",
    Role.LABEL_OBJECTS: "/labels/objects",
    Role.PERCEPTION_OBJECTS: "/perception/objects",
    Role.TRUTH_LIGHT: "/ground_truth/traffic_light",
    Role.TRUTH_OBJECTS: "/ground_truth/objects",
    Role.LIGHT_STATUS: "/carla/traffic_lights/status",
}

LIGHT_CLAIM_ROLES = (Role.LABEL_LIGHT, Role.PERCEPTION_LIGHT)
OBJECT_CLAIM_ROLES = (Role.LABEL_OBJECTS, Role.PERCEPTION_OBJECTS)

# Column layouts (name -> dtype). Tests check every table against these.
EGO_COLUMNS = {
    "frame": "int64",
    "stamp_ns": "int64",
    "x_m": "float64",
    "y_m": "float64",
    "yaw_rad": "float64",
    "speed_mps": "float64",  # norm of the twist (its frame differs between recorders)
}
# Road users (evidence) and object claims share one layout, one row per object per frame.
OBJECT_COLUMNS = {
    "frame": "int64",
    "stamp_ns": "int64",
    "track_id": "int64",
    "classification": "int64",  # derived_object_msgs Object.CLASSIFICATION_* code
    "x_m": "float64",
    "y_m": "float64",
    "yaw_rad": "float64",
    "speed_mps": "float64",
    "length_m": "float64",
    "width_m": "float64",
}
LIGHT_CLAIM_COLUMNS = {
    "frame": "int64",
    "stamp_ns": "int64",
    "has_light": "bool",
    "light_id": "int64",  # 0 when has_light is False
    "state": "string",  # a datalog.vocab.LightState value
    "confidence": "float64",
}
# One row per light: pose and trigger volume, both resolved into the map frame.
LIGHT_COLUMNS = {
    "light_id": "int64",
    "x_m": "float64",
    "y_m": "float64",
    "yaw_rad": "float64",
    "trigger_x_m": "float64",  # centre of the trigger volume, map frame
    "trigger_y_m": "float64",
    "trigger_yaw_rad": "float64",
    "trigger_length_m": "float64",  # full extent along trigger_yaw_rad
    "trigger_width_m": "float64",
}
# Which light governs the ego per frame, from the trigger volumes and the ego pose.
GOVERNING_COLUMNS = {
    "frame": "int64",
    "light_id": "int64",  # 0: none
    "stop_dist_m": "float64",  # distance along the ego heading to the stop line; NaN if none
}
# Simulator light states (evaluation only), carried forward: one row per frame and light.
LIGHT_STATUS_COLUMNS = {
    "frame": "int64",
    "light_id": "int64",
    "state": "string",  # a datalog.vocab.LightState value
}
JUNCTION_COLUMNS = {
    "junction_id": "int64",
    "signalized": "bool",
    "polygon": "object",  # np.ndarray of shape (n, 2), map frame
}


@dataclass(frozen=True)
class RoleCoverage:
    """How well one role of the contract was served by this log."""

    role: Role
    topic: str
    present: bool  # the topic exists in the log
    messages: int = 0  # decoded messages
    failed: int = 0  # messages that did not decode
    matched_frames: int = 0  # frames that found a message within the tolerance
    unmatched: int = 0  # messages that matched no frame (counted, never dropped silently)
    error: str = ""  # why the topic was lost, if it was
    # messages of a hot topic (odometry, object arrays, light claims, compressed images) that
    # rosbags decoded one by one: no batch template fit them (another layout, big-endian CDR,
    # damage), or the topic's connections have several definitions
    slow_path: int = 0

    @property
    def usable(self) -> bool:
        return self.present and self.messages > 0 and not self.error


@dataclass(frozen=True)
class CameraFrames:
    """Front-camera messages aligned to frames; images are decoded lazily, in batches."""

    frames: np.ndarray  # int64, the frame each message is aligned to
    stamps_ns: np.ndarray  # int64
    encoding: str  # "jpeg", "png", "bgr8", "bgra8", "rgb8"
    width: int
    height: int
    payloads: tuple[bytes, ...]

    def __len__(self) -> int:
        return len(self.payloads)

    def iter_batches(self, batch: int = 64) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Yield (frames, images) with images uint8 BGR of shape (n, h, w, 3)."""
        from audit.ingest.image_header import batch_size
        from audit.ingest.images import decode_images  # local: keeps cv2 off the import path

        batch = batch_size(batch, self.width, self.height)  # a batch's memory is bounded
        for start in range(0, len(self.payloads), batch):
            stop = start + batch
            yield (
                self.frames[start:stop],
                decode_images(self.payloads[start:stop], self.encoding, self.width, self.height),
            )


@dataclass(frozen=True)
class LogTables:
    """Everything the auditor reads from one log, as plain tables."""

    bag: str  # the log's file name without extension
    path: str
    ego: pd.DataFrame  # EGO_COLUMNS; one row per frame
    ego_id: int | None  # from vehicle_info; None when absent
    objects: pd.DataFrame  # OBJECT_COLUMNS; road users (evidence), ego dropped
    object_claims: dict[str, pd.DataFrame]  # claim topic -> OBJECT_COLUMNS
    light_claims: dict[str, pd.DataFrame]  # claim topic -> LIGHT_CLAIM_COLUMNS
    lights: pd.DataFrame  # LIGHT_COLUMNS
    governing: pd.DataFrame  # GOVERNING_COLUMNS; one row per frame
    junctions: pd.DataFrame  # JUNCTION_COLUMNS
    junctions_approximated: bool  # True: built around trigger volumes (no /map/junctions)
    camera: CameraFrames | None
    truth_light: pd.DataFrame | None  # LIGHT_CLAIM_COLUMNS; evaluation only
    truth_objects: pd.DataFrame | None  # OBJECT_COLUMNS; evaluation only
    coverage: dict[Role, RoleCoverage] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    light_status: pd.DataFrame | None = None  # LIGHT_STATUS_COLUMNS; evaluation only

    @property
    def n_frames(self) -> int:
        return len(self.ego)

    @property
    def stamps_ns(self) -> np.ndarray:
        stamps: np.ndarray = self.ego["stamp_ns"].to_numpy(dtype=np.int64)
        return stamps
