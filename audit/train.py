"""Training glue: the datasets of `audit.datasets`, then `perception`'s training on arrays.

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

from audit.datasets import (
    BLOCK_FRAMES,
    Dataset,
    behaviour_dataset,
    light_dataset,
    read_training_log,
)
from audit.errors import ConfigError
from audit.ingest.tables import Role
from perception import (
    FeatureDensity,
    LightModel,
    Model,
    default_config,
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
from perception.config import Task
from perception.train import EpochStats, TrainConfig, TrainReport, split_indices
from perception.train import train_behaviour_model as _train_behaviour
from perception.train import train_light_model as _train_light
from perception.weights import DENSITY_KEY

Say = Callable[[str], None]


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
        tables = read_training_log(Path(path), topics)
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
    if _is_bev(args.model):
        from audit.bev import train_bev_command

        train_bev_command(args.model, args.bags, args.out, _train_config(args), stride=args.stride)
        return 0
    train_command(
        args.model,
        args.bags,
        args.out,
        train=_train_config(args),
        stride=args.stride,
        labels=args.labels,
    )
    return 0


def _is_bev(model: str) -> bool:
    return default_config(model).task is Task.BEV


def _train_config(args: argparse.Namespace) -> TrainConfig:
    return TrainConfig(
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
