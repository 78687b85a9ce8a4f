"""Training glue: datasets from generated bags, then `perception`'s training on arrays.

`audit train MODEL --bags A.bag B.bag --out DIR` calls `train_command`. The traffic-light
model learns red (ground truth has a governing light and its state is red) versus not red
from the front camera; the behaviour model learns the six event classes of
`audit.signals.build_events` from bird's-eye rasters around each vehicle.
"""

from __future__ import annotations

import argparse
import shlex
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from audit.config import SignalConfig
from audit.errors import ConfigError, IngestError
from audit.ingest import read_log
from audit.ingest.tables import DEFAULT_TOPICS, LogTables, Role
from audit.signals.tracks import frame_period_s
from audit.train_args import BEHAVIOUR_LABELS
from datalog.vocab import PAPER_BEHAVIOURS, LightState
from perception import (
    FeatureDensity,
    LightModel,
    Model,
    default_config,
    resize_images,
    save_density,
    save_model,
    uncertainty_calibration,
)
from perception.calibration import (
    CALIBRATION_KEY,
    TEMPORAL_HALF_WINDOW,
    percentiles,
    temporal_spread,
)
from perception.config import ModelConfig, Task
from perception.raster import RASTER_CHANNELS, Pose, RasterSpec, rasterize
from perception.train import EpochStats, TrainConfig, TrainReport, split_indices
from perception.train import train_behaviour_model as _train_behaviour
from perception.train import train_light_model as _train_light
from perception.weights import DENSITY_KEY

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


def _read(path: Path, topics: Mapping[Role, str]) -> LogTables:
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
        tables = _read(Path(path), topics or {})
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


def _behaviour_events(
    path: Path, tables: LogTables, labels: str, signals: SignalConfig | None
) -> tuple[pd.DataFrame, str]:
    """The events to label rasters with, and where they came from: the simulator's answer key
    (`<stem>.behaviours.csv`, what SUMO knows) or the trajectory rules of `build_events`."""
    from audit.signals.events import build_events  # local: signals is a sibling floor's work
    from audit.sim.truth import behaviours_path, read_behaviours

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
        tables = _read(Path(path), topics or {})
        events, origin = _behaviour_events(Path(path), tables, labels, signals)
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


def _format_report(report: TrainReport) -> str:
    lines = [
        f"{report.model}: validation accuracy {report.accuracy:.4f} "
        f"({report.n_val} held out, {report.n_train} trained, best epoch {report.best_epoch})"
    ]
    for name, m in report.per_class.items():
        lines.append(
            f"  {name:18s} precision {m.precision:.3f} recall {m.recall:.3f} "
            f"f1 {m.f1:.3f} support {m.support}"
        )
    return "\n".join(lines)


def train_command(
    model: str,
    bags: Sequence[Path],
    out: Path | None = None,
    *,
    train: TrainConfig | None = None,
    topics: Mapping[Role, str] | None = None,
    stride: int = 1,
    labels: str = "auto",
    command_line: str = "",
    say: Say | None = print,
) -> TrainReport:
    """Build the dataset for `model` from `bags`, train, write weights + JSON into `out`.

    `out` defaults to perception/weights/. Returns the validation report, also stored in
    the model's JSON config as `metrics`.
    """
    if not bags:
        raise ConfigError("audit train: give at least one bag with --bags")
    cfg = default_config(model)
    train = train or TrainConfig()

    def epoch_line(s: EpochStats) -> None:
        if say:
            say(f"epoch {s.epoch}/{s.epochs}: loss {s.train_loss:.4f} val acc {s.val_accuracy:.4f}")

    trained: Model
    if cfg.task is Task.TRAFFIC_LIGHT:
        data = light_dataset(bags, cfg, topics=topics, stride=stride, say=say)
        trained, report = _train_light(
            data.inputs, data.labels, train, epoch_line, name=model, groups=data.groups
        )
    else:
        data = behaviour_dataset(bags, cfg, topics=topics, labels=labels, say=say)
        trained, report = _train_behaviour(
            data.inputs, data.labels, train, epoch_line, name=model, groups=data.groups
        )
    metrics = {**report.to_dict(), "bags": list(data.bags), "train_config": asdict(train)}
    if isinstance(trained, LightModel):
        if hasattr(trained.net, "embed"):  # a registered net without one gets no density
            trained.density = _fit_density(trained, data, train)
            metrics[DENSITY_KEY] = save_density(trained.density, model, out)
        metrics[CALIBRATION_KEY] = _light_calibration(trained, data, train)
        temporal = _temporal_calibration(trained, bags, data, train, topics or {})
        if temporal is not None:  # logs without light layout have no governing light
            metrics[CALIBRATION_KEY]["temporal"] = temporal
            metrics[CALIBRATION_KEY]["temporal_half_window"] = TEMPORAL_HALF_WINDOW
        elif say:
            say("no temporal calibration: no validation frame with a governing light in the logs")
    command = command_line or _describe(model, bags, out, train, stride, labels)
    path = save_model(trained, out, training_command=command, metrics=metrics)
    if say:
        say(_format_report(report))
        if CALIBRATION_KEY in metrics:
            calib = metrics[CALIBRATION_KEY]
            kinds = [k for k in ("aleatoric", "epistemic", "distance", "temporal") if k in calib]
            bars = ", ".join(f"{kind} {calib[kind][95]:.3f}" for kind in kinds)
            say(f"calibration on {calib['frames']} held-out governed frames, 0.95 quantile: {bars}")
        written = [path, path.with_suffix(".pt")]
        if DENSITY_KEY in metrics:
            written.append(path.with_name(metrics[DENSITY_KEY]["file"]))
        say("wrote " + ", ".join(map(str, written)))
    return report


def _fit_density(model: LightModel, data: Dataset, train: TrainConfig) -> FeatureDensity:
    """The feature density of the training split (the frames the weights were fitted on)."""
    fit, _ = split_indices(len(data.labels), train.val_fraction, train.seed, data.groups)
    feats = model.embeddings(data.inputs[fit], batch=train.batch)
    return FeatureDensity.fit(feats, data.labels[fit])


def _light_calibration(model: Model, data: Dataset, train: TrainConfig) -> dict[str, Any]:
    """Uncertainty percentiles on the validation frames a light governs (the frames the audit
    asks the model about); the same split `_fit` held out, so never a trained-on frame."""
    _, val = split_indices(len(data.labels), train.val_fraction, train.seed, data.groups)
    if data.governed is not None:
        val = val[data.governed[val]]
    if not len(val):
        raise ConfigError("audit train: no validation frame with a governing light to calibrate")
    return uncertainty_calibration(model.predict(data.inputs[val], batch=train.batch))


def _temporal_calibration(
    model: LightModel,
    bags: Sequence[Path],
    data: Dataset,
    train: TrainConfig,
    topics: Mapping[Role, str],
) -> list[float] | None:
    """Percentiles of the temporal spread (perception.calibration.temporal_spread) on the
    governed frames of the validation blocks, every frame of them (the audit asks about every
    frame; training may have used a stride), the window never reaching outside its block: like
    the other calibrations, on frames the weights were never fitted on. None where no such
    frame has a governing light (logs without the traffic-light layout)."""
    _, val = split_indices(len(data.labels), train.val_fraction, train.seed, data.groups)
    blocks = np.unique(data.groups[val])
    values: list[np.ndarray] = []
    for b, path in enumerate(bags):
        mine = blocks[blocks // 1_000_000 == b] % 1_000_000
        if not len(mine):
            continue
        tables = _read(Path(path), topics)
        assert tables.camera is not None  # light_dataset checked it
        block_of = np.arange(tables.n_frames) // BLOCK_FRAMES
        held = np.isin(block_of, mine)
        prob = np.full(tables.n_frames, np.nan)
        for frames, images in tables.camera.iter_batches(256):
            keep = held[frames]
            if keep.any():
                prob[frames[keep]] = model.predict(images[keep], batch=train.batch).prob_red
        # one id per (block, light): a window stops where the light changes and at its block's
        # edge (the neighbouring block may be a training one)
        light = tables.governing["light_id"].to_numpy().astype(np.int64)
        ids = np.where(held & (light != 0), block_of * 1_000_000 + light, 0)
        values.append(temporal_spread(prob, ids)[ids != 0])
    if not values or not np.isfinite(np.concatenate(values)).any():
        return None
    return percentiles(np.concatenate(values))


def _describe(
    model: str,
    bags: Sequence[Path],
    out: Path | None,
    train: TrainConfig,
    stride: int,
    labels: str = "auto",
) -> str:
    parts = ["audit", "train", model, "--bags", *map(str, bags)]
    if out is not None:
        parts += ["--out", str(out)]
    parts += ["--epochs", str(train.epochs), "--anneal-epochs", str(train.anneal_epochs)]
    parts += ["--seed", str(train.seed), "--stride", str(stride)]
    if train.ood_weight > 0:
        parts += ["--ood-weight", str(train.ood_weight)]
    if train.balance > 0:
        parts += ["--balance", str(train.balance)]
    if train.select != "accuracy":
        parts += ["--select", train.select]
    if labels != "auto":
        parts += ["--labels", labels]
    return shlex.join(parts)


def run_train(args: argparse.Namespace) -> int:
    if min(args.epochs, args.batch, args.stride, args.threads) < 1:
        raise ConfigError("audit train: --epochs, --batch, --stride and --threads must be >= 1")
    if args.ood_weight < 0:
        raise ConfigError(f"audit train: --ood-weight must be >= 0, got {args.ood_weight}")
    if not args.balance >= 0:  # NaN too
        raise ConfigError(f"audit train: --balance must be >= 0, got {args.balance}")
    train = TrainConfig(
        epochs=args.epochs,
        seed=args.seed,
        batch=args.batch,
        lr=args.lr,
        anneal_epochs=args.anneal_epochs,
        threads=args.threads,
        ood_weight=args.ood_weight,
        balance=args.balance,
        select=args.select,
    )
    train_command(
        args.model, args.bags, args.out, train=train, stride=args.stride, labels=args.labels
    )
    return 0


@dataclass(frozen=True)
class LightEvaluation:
    bag: str
    frames: int
    red_frames: int
    accuracy: float
    red_recall: float
    red_precision: float
    mean_aleatoric: float
    mean_epistemic: float


def evaluate_light_model(
    bags: Sequence[Path],
    model: str = "tl_evidential",
    weights_dir: Path | None = None,
    *,
    topics: Mapping[Role, str] | None = None,
) -> list[LightEvaluation]:
    """Score a trained traffic-light model per bag against /ground_truth/traffic_light."""
    from perception import load_light_model

    net = load_light_model(model, weights_dir)
    out = []
    for path in bags:
        data = light_dataset([path], net.config, topics=topics)
        pred = net.predict(data.inputs)
        y = data.labels == 1
        hit = pred.is_red
        out.append(
            LightEvaluation(
                bag=Path(path).name,
                frames=len(y),
                red_frames=int(y.sum()),
                accuracy=float(np.mean(hit == y)),
                red_recall=float(hit[y].mean()) if y.any() else float("nan"),
                red_precision=float(y[hit].mean()) if hit.any() else float("nan"),
                mean_aleatoric=float(pred.aleatoric.mean()),
                mean_epistemic=float(pred.epistemic.mean()),
            )
        )
    return out
