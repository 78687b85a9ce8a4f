"""Bird's-eye perception glue: logs with the surround rig -> training arrays, and a trained
model's grids -> the `offline/objects` claim stream and the epistemic uncertainty ahead.

`audit train bev_lss --bags ...` builds the dataset here (images from the six surround
topics, labels from /ground_truth/bev) and trains with `perception.bev_train`.
`offline_objects(tables, path, model)` runs the model on a log and returns the objects table
(OBJECT_COLUMNS, map frame) of the vehicles it sees standing still ahead of the ego, and the
per-frame uncertainty ahead; a log without the rig gives None and one warning line.
"""

from __future__ import annotations

import math
import shlex
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from audit.errors import ConfigError
from audit.ingest.surround import (
    SurroundFrames,
    SurroundMissing,
    decode_grid,
    missing_rig,
    read_bev_truth,
    read_surround,
)
from audit.ingest.tables import OBJECT_COLUMNS, LogTables
from perception.bev import BevModel, camera_names, rig_of, uncertainty_ahead, vehicle_boxes
from perception.bev_train import THRESHOLD_KEY, BevEpoch, BevReport, train_bev_model
from perception.config import ModelConfig
from perception.train_config import TrainConfig
from perception.weights import save_model

Say = Callable[[str], None]
CLS_CAR = 6  # derived_object_msgs Object.CLASSIFICATION_CAR
STILL_MPS = 0.5  # a grid box that moved less than this (map frame) between frames stands still
STILL_FRAMES = 3  # ... over this many consecutive frames
MATCH_M = 2.0  # a box within this of one in the previous frame is the same object
AHEAD_M = (0.0, 50.0)  # the offline objects stream holds boxes this far ahead
AHEAD_HALF_WIDTH_M = 6.0  # ... and this far to either side (the ego's lane and its neighbours)
RIG_TOLERANCE = 1e-3
BLOCK_FRAMES = 100  # validation holds out whole blocks of frames (as audit.datasets)


@dataclass(frozen=True)
class BevDataset:
    images: np.ndarray  # uint8 (n, cameras, h, w, 3)
    grids: np.ndarray  # uint8 (n, cells, cells)
    groups: np.ndarray  # int64 (n,), bag index * 1e6 + frame block
    bags: tuple[str, ...]


def rig_mismatch(frames: SurroundFrames, cfg: ModelConfig) -> str:
    """'' when the log's rig is the one the model was built for, else what differs."""
    for cam, want in zip(frames.cameras, rig_of(cfg), strict=True):
        scale = cfg.input_width / cam.width
        got = (cam.f_px * scale, cam.cx * scale, cam.cy * scale, cam.z_m)
        exp = (want.f_px, want.cx, want.cy, want.height_m)
        if any(
            abs(a - b) > RIG_TOLERANCE * max(1.0, abs(b)) for a, b in zip(got, exp, strict=True)
        ):
            return f"camera {cam.name}: intrinsics or mount height differ from the model's"
        d_yaw = math.remainder(cam.yaw_rad - want.yaw_rad, math.tau)
        if abs(d_yaw) > 1e-3 or cam.height * cfg.input_width != cam.width * cfg.input_height:
            return f"camera {cam.name}: yaw or aspect ratio differ from the model's"
    return ""


def bev_dataset(
    bags: Sequence[Path], cfg: ModelConfig, *, stride: int = 1, say: Say | None = None
) -> BevDataset:
    names = camera_names(cfg)
    images, grids, groups = [], [], []
    for b, path in enumerate(bags):
        # the truth's own stamps are the frame clock: training needs no other topic
        truth_ns, payloads = read_bev_truth(Path(path))
        if not len(truth_ns):
            raise ConfigError(f"{path}: no /ground_truth/bev to train {cfg.name} on")
        frames = read_surround(Path(path), names, truth_ns)
        if isinstance(frames, SurroundMissing):
            raise ConfigError(f"{path}: cannot train {cfg.name}: {frames.why}")
        bad = rig_mismatch(frames, cfg)
        if bad:
            raise ConfigError(f"{path}: cannot train {cfg.name}: {bad}")
        rows = np.arange(len(frames))[::stride]
        images.append(frames.images(rows))
        grids.append(np.stack([decode_grid(payloads[int(frames.frames[r])]) for r in rows]))
        groups.append(b * 1_000_000 + frames.frames[rows] // BLOCK_FRAMES)
        if say:
            say(f"{path}: {len(rows)} frames")
    return BevDataset(
        np.concatenate(images),
        np.concatenate(grids),
        np.concatenate(groups).astype(np.int64),
        tuple(str(p) for p in bags),
    )


def train_bev_command(
    model: str,
    bags: Sequence[Path],
    out: Path | None,
    train: TrainConfig,
    *,
    stride: int = 1,
    command_line: str = "",
    say: Say | None = print,
) -> BevReport:
    from perception import default_config

    cfg = default_config(model)
    data = bev_dataset(bags, cfg, stride=stride, say=say)

    def epoch_line(s: BevEpoch) -> None:
        if say:
            ious = " ".join(f"{k} {v:.3f}" for k, v in s.val_iou.items())
            say(f"epoch {s.epoch}/{s.epochs}: loss {s.train_loss:.4f} val IoU {ious}")

    trained, report = train_bev_model(
        data.images, data.grids, train, epoch_line, name=model, groups=data.groups
    )
    metrics = {**report.to_dict(), "bags": list(data.bags), "train_config": asdict(train)}
    metrics[THRESHOLD_KEY] = report.threshold
    parts = ["audit", "train", model, "--bags", *map(str, bags)]
    if out is not None:
        parts += ["--out", str(out)]
    parts += ["--epochs", str(train.epochs), "--anneal-epochs", str(train.anneal_epochs)]
    parts += ["--batch", str(train.batch), "--lr", str(train.lr)]
    parts += ["--seed", str(train.seed), "--stride", str(stride)]
    command = command_line or shlex.join(parts)
    path = save_model(trained, out, training_command=command, metrics=metrics)
    if say:
        ious = ", ".join(f"{k} {v:.3f}" for k, v in report.iou.items())
        held = f"{report.n_val} held out, best epoch {report.best_epoch}"
        say(f"{model}: validation IoU {ious} ({held})")
        say(f"static threshold of the epistemic uncertainty ahead: {report.threshold['value']:.4f}")
        say(f"wrote {path}, {path.with_suffix('.pt')}")
    return report


# ---- the offline objects stream ----


@dataclass(frozen=True)
class BevRun:
    """What the bird's-eye model gave on one log."""

    objects: pd.DataFrame  # OBJECT_COLUMNS: the vehicles standing still ahead (map frame)
    uncertainty_ahead: np.ndarray  # float (n_frames,), NaN where the rig had no picture
    seen: np.ndarray  # int (n_frames,): vehicle boxes ahead the model saw (moving or not)
    threshold: float  # the model's static threshold (NaN when its config has none)


def static_threshold(cfg: ModelConfig) -> float:
    entry = cfg.metrics.get(THRESHOLD_KEY)
    if isinstance(entry, dict) and "value" in entry:
        return float(entry["value"])
    return float("nan")


def run_bev(tables: LogTables, path: Path, model: BevModel, *, batch: int = 8) -> BevRun | str:
    """The model over the log; a string (the warning) when the log has no usable rig."""
    frames = read_surround(path, camera_names(model.config), tables.stamps_ns)
    if isinstance(frames, SurroundMissing):
        return f"no offline/objects stream: {frames.why}"
    bad = rig_mismatch(frames, model.config)
    if bad:
        return f"no offline/objects stream: {bad}"
    n = tables.n_frames
    ahead = np.full(n, np.nan)
    seen = np.zeros(n, dtype=np.int64)
    boxes: dict[int, list[tuple[float, float, float, float, float]]] = {}
    ego = tables.ego
    vehicle = model.config.label_names.index("vehicle")
    for fr, images in frames.iter_batches(batch):
        pred = model.predict(images, batch=batch)
        ahead[fr] = uncertainty_ahead(pred.epistemic, model.cell_m)
        for i, f in enumerate(fr.tolist()):
            row = ego.iloc[f]
            c, s = math.cos(row.yaw_rad), math.sin(row.yaw_rad)
            mine = []
            for bx in vehicle_boxes(pred.label[i], model.cell_m, vehicle):
                if not (AHEAD_M[0] <= bx.fwd_m <= AHEAD_M[1]):
                    continue
                if abs(bx.left_m) > AHEAD_HALF_WIDTH_M:
                    continue
                x = row.x_m + c * bx.fwd_m - s * bx.left_m
                y = row.y_m + s * bx.fwd_m + c * bx.left_m
                mine.append((x, y, row.yaw_rad + bx.yaw_rad, bx.length_m, bx.width_m))
            boxes[f] = mine
            seen[f] = len(mine)
    return BevRun(_still(boxes, tables), ahead, seen, static_threshold(model.config))


def _still(
    boxes: dict[int, list[tuple[float, float, float, float, float]]], tables: LogTables
) -> pd.DataFrame:
    """Boxes that stayed put (map frame) over STILL_FRAMES frames, with a track id each."""
    stamps = tables.stamps_ns
    rows: list[dict[str, float | int]] = []
    tracks: list[tuple[float, float, int, int]] = []  # x, y, id, frames still
    next_id = 1
    prev_frame = -10
    for f in sorted(boxes):
        dt = (stamps[f] - stamps[prev_frame]) * 1e-9 if prev_frame >= 0 else 0.0
        if f - prev_frame > 1:
            tracks = []
        new_tracks = []
        for x, y, yaw, length, width in boxes[f]:
            best = None
            for tx, ty, tid, n_still in tracks:
                d = math.hypot(x - tx, y - ty)
                if d <= MATCH_M and (best is None or d < best[0]):
                    best = (d, tid, n_still)
            if best is None:
                tid, n_still = next_id, 0
                next_id += 1
            else:
                d, tid, n_still = best
                n_still = n_still + 1 if dt > 0 and d / dt <= STILL_MPS else 0
            new_tracks.append((x, y, tid, n_still))
            if n_still >= STILL_FRAMES:
                rows.append(
                    {
                        "frame": f,
                        "stamp_ns": int(stamps[f]),
                        "track_id": tid,
                        "classification": CLS_CAR,
                        "x_m": x,
                        "y_m": y,
                        "yaw_rad": yaw,
                        "speed_mps": 0.0,
                        "length_m": length,
                        "width_m": width,
                    }
                )
        tracks = new_tracks
        prev_frame = f
    df = pd.DataFrame(rows, columns=list(OBJECT_COLUMNS))
    return df[list(OBJECT_COLUMNS)].astype(OBJECT_COLUMNS)


OFFLINE_OBJECTS_SOURCE = "offline/objects"


@dataclass(frozen=True)
class BevGate:
    """The frames the obstacle reasoning is invoked on: the uncertainty ahead passes the
    model's static threshold (`--invoke uncertainty`)."""

    uncertainty: np.ndarray  # float (n_frames,), NaN where the rig had no picture
    threshold: float

    def hot_frames(self) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            hot = self.uncertainty > self.threshold
        return np.flatnonzero(hot).astype(np.int64)


def add_offline_objects(
    tables: LogTables, path: Path, model_name: str, weights: Path | None, batch: int
) -> tuple[LogTables, BevGate | None, BevRun | None]:
    """Run the bird's-eye model; add its still vehicles ahead as `offline/objects`. A log
    without the surround rig loses only this stream: the tables get one warning, and the
    model is not even loaded (a weights folder holding only the light model still works)."""
    import dataclasses

    from perception import default_config, load_model

    def warned(why: str) -> tuple[LogTables, None, None]:
        warning = f"{tables.path}: {OFFLINE_OBJECTS_SOURCE}: {why}"
        return dataclasses.replace(tables, warnings=(*tables.warnings, warning)), None, None

    absent = missing_rig(path, camera_names(default_config(model_name)))
    if absent:
        return warned(f"no offline/objects stream: {absent}")
    model = load_model(model_name, weights)
    if not isinstance(model, BevModel):
        raise ConfigError(f"[perception] bev_model = {model_name!r} is not a bird's-eye model")
    run = run_bev(tables, path, model, batch=batch)
    if isinstance(run, str):
        return warned(run)
    claims = dict(tables.object_claims)
    claims[OFFLINE_OBJECTS_SOURCE] = run.objects
    tables = dataclasses.replace(tables, object_claims=claims)
    return tables, BevGate(run.uncertainty_ahead, run.threshold), run
