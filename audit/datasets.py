"""Training datasets from logs, built in one place: camera frames labelled red / not red from
/ground_truth/traffic_light for the light model, bird's-eye rasters of each behaviour event for
the behaviour model. `audit/train.py` is the glue that feeds them to `perception`'s trainer.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from audit.config import SignalConfig
from audit.errors import ConfigError, IngestError
from audit.ingest import read_log
from audit.ingest.tables import DEFAULT_TOPICS, LogTables, Role
from audit.signals.events import build_events
from audit.signals.tracks import frame_period_s
from audit.sim.truth import behaviours_path, read_behaviours
from audit.train_args import BEHAVIOUR_LABELS
from datalog.vocab import PAPER_BEHAVIOURS, LightState
from perception import default_config, resize_images
from perception.config import ModelConfig
from perception.raster import RASTER_CHANNELS, Pose, RasterSpec, rasterize

Say = Callable[[str], None]
BLOCK_FRAMES = 100  # validation holds out whole blocks of frames: neighbours are near-twins
TRAIL_S = 2.0  # past trajectory drawn into a behaviour raster
SAMPLES_PER_EVENT = 8  # frames sampled evenly inside each event


@dataclass(frozen=True)
class Dataset:
    inputs: np.ndarray  # light: uint8 (n, h, w, 3); behaviour: uint8 (n, C, H, W)
    labels: np.ndarray  # int64 indices into the model's label names
    groups: np.ndarray  # int64, split unit: (bag, block of frames)
    bags: tuple[str, ...]
    governed: np.ndarray | None = None  # light: bool, a light governs the ego on that frame


def _truth_at(
    truth: pd.DataFrame | None, frames: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(known, has_light, red) per camera frame from /ground_truth/traffic_light; has_light and
    red are False where the truth has no row for the frame (known False)."""
    n = len(frames)
    known, has, red = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)
    if truth is None or truth.empty:
        return known, has, red
    by_frame = truth.drop_duplicates("frame").set_index("frame")
    known = np.isin(frames, by_frame.index.to_numpy())
    rows = by_frame.loc[frames[known]]
    has[known] = rows["has_light"].to_numpy(dtype=bool)
    red[known] = has[known] & (rows["state"].to_numpy() == LightState.RED)
    return known, has, red


def red_labels(truth: pd.DataFrame | None, frames: np.ndarray) -> np.ndarray:
    """Per camera frame: 1 red, 0 not red, -1 no ground truth for that frame."""
    known, _, red = _truth_at(truth, frames)
    return np.where(known, red.astype(np.int64), -1)


def read_training_log(path: Path, topics: Mapping[Role, str]) -> LogTables:
    """A log as training reads it: the default topics, remapped by `topics`."""
    return read_log(path, {**DEFAULT_TOPICS, **topics})


def light_dataset(
    bags: Sequence[Path],
    config: ModelConfig,
    *,
    topics: Mapping[Role, str] | None = None,
    stride: int = 1,
    say: Say | None = None,
) -> Dataset:
    """Camera frames resized to the model's input, labelled from /ground_truth/traffic_light."""
    images: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    groups: list[np.ndarray] = []
    governed: list[np.ndarray] = []
    for b, path in enumerate(bags):
        tables = read_training_log(Path(path), topics or {})
        if tables.camera is None or len(tables.camera) == 0:
            raise IngestError(f"{path}: no front-camera images (role camera / camera_compressed)")
        if tables.truth_light is None or tables.truth_light.empty:
            raise IngestError(f"{path}: no ground truth on role {Role.TRUTH_LIGHT.value}")
        first = len(labels)
        for frames, batch in tables.camera.iter_batches(256):
            known, has_light, red = _truth_at(tables.truth_light, frames)
            ok = known & (frames % stride == 0)
            images.append(resize_images(batch[ok], config.input_height, config.input_width))
            labels.append(red[ok].astype(np.int64))
            governed.append(has_light[ok])
            groups.append(b * 1_000_000 + frames[ok] // BLOCK_FRAMES)
        if say:
            mine = np.concatenate(labels[first:]) if labels[first:] else np.zeros(0)
            say(f"{path}: {len(mine)} labelled frames, {int(mine.sum())} red")
    if not labels or not sum(len(x) for x in labels):
        raise IngestError(f"no labelled camera frames in {', '.join(map(str, bags))}")
    return Dataset(
        np.concatenate(images),
        np.concatenate(labels),
        np.concatenate(groups),
        _names(bags),
        governed=np.concatenate(governed),
    )


def _names(bags: Sequence[Path]) -> tuple[str, ...]:
    return tuple(Path(b).name for b in bags)


def _vehicle_poses(tables: LogTables) -> pd.DataFrame:
    """frame, track_id, x_m, y_m, yaw_rad, length_m, width_m of every vehicle, ego as -1."""
    cols = ["frame", "track_id", "x_m", "y_m", "yaw_rad", "length_m", "width_m"]
    ego = tables.ego.assign(track_id=-1, length_m=4.6, width_m=2.0)[cols]
    return pd.concat([ego, tables.objects[cols]], ignore_index=True)


def behaviour_samples(
    tables: LogTables, events: pd.DataFrame, spec: RasterSpec, bag_index: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rasters, label indices, groups) from a few frames inside each behaviour event."""
    names = [b.value for b in PAPER_BEHAVIOURS]
    order = list(default_config("behaviour_resnext").label_names)
    poses = _vehicle_poses(tables)
    by_frame = {f: g.to_numpy() for f, g in poses.groupby("frame")[poses.columns[1:]]}
    tracks = {t: g.sort_values("frame") for t, g in poses.groupby("track_id")}
    areas = [np.asarray(p) for p in tables.junctions["polygon"]]
    trail_frames = max(2, round(TRAIL_S / frame_period_s(tables)))
    rasters, labels, groups = [], [], []
    for ev in events[events["behaviour"].isin(names)].itertuples():
        track = tracks.get(int(ev.track_id))
        if track is None:
            continue
        n = SAMPLES_PER_EVENT
        for frame in np.unique(np.linspace(ev.first_frame, ev.last_frame, n).round()):
            rows = track[track["frame"] <= frame].tail(trail_frames)
            if rows.empty or int(rows["frame"].iloc[-1]) != frame:
                continue
            me = rows.iloc[-1]
            here = by_frame[int(frame)]
            others = here[here[:, 0] != ev.track_id][:, 1:]
            rasters.append(
                rasterize(
                    Pose(float(me.x_m), float(me.y_m), float(me.yaw_rad)),
                    (float(me.length_m), float(me.width_m)),
                    others=others,
                    areas=areas,
                    trail_xy_m=rows[["x_m", "y_m"]].to_numpy(),
                    spec=spec,
                )
            )
            labels.append(order.index(str(ev.behaviour)))
            groups.append(bag_index * 1_000_000 + int(ev.event_id))
    shape = (0, len(RASTER_CHANNELS), spec.size_px, spec.size_px)
    return (
        np.stack(rasters) if rasters else np.zeros(shape, dtype=np.uint8),
        np.asarray(labels, dtype=np.int64),
        np.asarray(groups, dtype=np.int64),
    )


def behaviour_events(
    path: Path, tables: LogTables, labels: str, signals: SignalConfig | None
) -> tuple[pd.DataFrame, str]:
    """The events to label rasters with, and where they came from: the simulator's answer key
    (`<stem>.behaviours.csv`, what SUMO knows) or the trajectory rules of `build_events`."""
    if labels not in BEHAVIOUR_LABELS:
        raise ConfigError(f"--labels {labels!r}: expected one of {', '.join(BEHAVIOUR_LABELS)}")
    key = behaviours_path(path)
    if labels == "truth" or (labels == "auto" and key.is_file()):
        try:
            truth = read_behaviours(key)
        except FileNotFoundError:
            raise ConfigError(
                f"{path}: --labels truth needs {key.name} beside the log (written by "
                "`audit simulate`); use --labels trajectory for logs without one"
            ) from None
        except (OSError, ValueError) as err:
            raise ConfigError(f"{key}: cannot read the behaviour answer key ({err})") from err
        return truth.assign(event_id=np.arange(len(truth), dtype=np.int64)), key.name
    return build_events(tables, signals or SignalConfig()), "trajectory events"


def behaviour_dataset(
    bags: Sequence[Path],
    config: ModelConfig,
    *,
    topics: Mapping[Role, str] | None = None,
    signals: SignalConfig | None = None,
    labels: str = "auto",
    say: Say | None = None,
) -> Dataset:
    spec = RasterSpec(config.input_height, float(config.arch.get("resolution_m", 0.5)))
    parts = []
    for b, path in enumerate(bags):
        tables = read_training_log(Path(path), topics or {})
        events, origin = behaviour_events(Path(path), tables, labels, signals)
        parts.append(behaviour_samples(tables, events, spec, b))
        if say:
            say(
                f"{path}: {len(parts[-1][1])} behaviour samples from {len(events)} events "
                f"({origin})"
            )
    x, y, g = (np.concatenate([p[i] for p in parts]) for i in range(3))
    if not len(y):
        raise IngestError(f"no behaviour events in {', '.join(map(str, bags))}")
    return Dataset(x, y, g, _names(bags))
