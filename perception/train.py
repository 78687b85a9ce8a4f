"""Training on arrays: evidential loss, annealed KL, a held-out split and a metrics report.

Deterministic for a seed on the CPU: the init, the split, the batch order and the
augmentation all draw from generators seeded here, and torch runs on a fixed thread count.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import cv2
import numpy as np
import torch
from torch import Tensor

from perception.config import ModelConfig, Task
from perception.errors import ModelError
from perception.evidential import (
    annealing_coefficient,
    dirichlet_alpha,
    evidential_mse_loss,
    zero_evidence_loss,
)
from perception.models import BehaviourModel, LightModel, Model, resize_images
from perception.registry import create_model

# re-exported: they live in the torch-free train_config (the CLI is built from them)
from perception.train_config import SELECT as SELECT
from perception.train_config import TrainConfig as TrainConfig


@dataclass(frozen=True)
class EpochStats:
    epoch: int  # 1-based
    epochs: int
    train_loss: float
    val_accuracy: float
    kl_weight: float


@dataclass(frozen=True)
class ClassMetrics:
    precision: float
    recall: float
    f1: float
    support: int


@dataclass(frozen=True)
class TrainReport:
    model: str
    accuracy: float  # on the validation split, with the kept (best) weights
    per_class: dict[str, ClassMetrics]
    n_train: int
    n_val: int
    best_epoch: int
    seed: int
    history: tuple[EpochStats, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


Progress = Callable[[EpochStats], None]


def class_metrics(
    truth: np.ndarray, pred: np.ndarray, label_names: tuple[str, ...]
) -> dict[str, ClassMetrics]:
    out: dict[str, ClassMetrics] = {}
    for i, name in enumerate(label_names):
        tp = int(np.sum((pred == i) & (truth == i)))
        fp = int(np.sum((pred == i) & (truth != i)))
        fn = int(np.sum((pred != i) & (truth == i)))
        precision = tp / (tp + fp) if tp + fp else 0.0
        recall = tp / (tp + fn) if tp + fn else 0.0
        f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
        out[name] = ClassMetrics(precision, recall, f1, tp + fn)
    return out


def split_indices(
    n: int, val_fraction: float, seed: int, groups: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(train, val) indices. With groups, whole groups go to validation: neighbouring frames
    of a log are near-duplicates, and splitting them would leak the answer."""
    rng = np.random.default_rng(seed)
    if groups is None:
        order = rng.permutation(n)
        n_val = max(1, round(n * val_fraction)) if n > 1 else 0
        return np.sort(order[n_val:]), np.sort(order[:n_val])
    groups = np.asarray(groups)
    if len(groups) != n:
        raise ModelError(f"groups has {len(groups)} entries for {n} samples")
    unique = rng.permutation(np.unique(groups))
    sizes = np.array([np.sum(groups == g) for g in unique])
    k = int(np.searchsorted(np.cumsum(sizes), n * val_fraction)) + 1
    val_mask = np.isin(groups, unique[: min(k, len(unique) - 1)])
    return np.flatnonzero(~val_mask), np.flatnonzero(val_mask)


def _label_indices(labels: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    arr = np.asarray(labels)
    if arr.dtype.kind in "US" or arr.dtype == object:
        lookup = {n: i for i, n in enumerate(names)}
        bad = sorted({str(v) for v in arr if str(v) not in lookup})
        if bad:
            raise ModelError(f"unknown label {bad[0]!r}; labels are: {', '.join(names)}")
        return np.array([lookup[str(v)] for v in arr], dtype=np.int64)
    idx = arr.astype(np.int64)
    if len(idx) and (idx.min() < 0 or idx.max() >= len(names)):
        raise ModelError(f"label indices must lie in 0..{len(names) - 1}")
    return idx


Corruption = Callable[[np.ndarray, np.random.Generator], np.ndarray]


def _darken_noisy(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    gain = rng.uniform(0.06, 0.35)
    gamma = rng.uniform(1.0, 1.8)  # crushes the shadows further, as a cheap sensor would
    dark = 255.0 * (img / 255.0) ** gamma * gain
    out: np.ndarray = dark + rng.normal(0.0, rng.uniform(3.0, 14.0), img.shape)
    return out


def _haze(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    veil = rng.uniform(0.5, 0.9)
    colour = rng.uniform(140.0, 235.0) + rng.uniform(-12.0, 12.0, 3)
    out: np.ndarray = img * (1.0 - veil) + colour * veil
    return out


def _blur(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    sigma_px = rng.uniform(2.5, 6.0)
    return np.asarray(cv2.GaussianBlur(img, (0, 0), sigma_px), dtype=np.float64)


def _colour_cast(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    gains = rng.uniform(0.3, 1.7, 3) * rng.uniform(0.4, 1.0)
    out: np.ndarray = img * gains
    return out


CORRUPTIONS: tuple[Corruption, ...] = (_darken_noisy, _haze, _blur, _colour_cast)


def corrupt_images(images: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Generic degradations of uint8 images (n, h, w, 3): one of `CORRUPTIONS` per image, and
    half the time a second one on top, so that combinations (dark and tinted) are seen too.

    Deliberately not the simulator's weather: the model must learn "degraded means unsure",
    not the look of one renderer's rain or night.
    """
    out = np.empty_like(images)
    for i, img in enumerate(images):
        picks = rng.choice(len(CORRUPTIONS), size=1 + int(rng.random() < 0.5), replace=False)
        x = img.astype(np.float64)
        for k in picks:
            x = CORRUPTIONS[int(k)](x, rng)
        out[i] = np.clip(x, 0.0, 255.0).round().astype(np.uint8)
    return out


def _augment(x: Tensor, gen: torch.Generator) -> Tensor:
    flip = torch.rand(len(x), generator=gen) < 0.5
    x = x.clone()
    x[flip] = x[flip].flip(dims=[3])
    return x


def _fit(
    model: Model,
    inputs: np.ndarray,
    labels: np.ndarray,
    cfg: TrainConfig,
    progress: Progress | None,
    groups: np.ndarray | None,
) -> TrainReport:
    names = model.config.label_names
    y = _label_indices(labels, names)
    if len(inputs) != len(y):
        raise ModelError(f"model {model.name}: {len(inputs)} inputs but {len(y)} labels")
    if len(y) < 2:
        raise ModelError(f"model {model.name}: need at least 2 samples to train, got {len(y)}")
    train_idx, val_idx = split_indices(len(y), cfg.val_fraction, cfg.seed, groups)
    gen = torch.Generator().manual_seed(cfg.seed)
    onehot = torch.nn.functional.one_hot(torch.from_numpy(y), len(names)).float()
    opt = torch.optim.AdamW(model.net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=cfg.lr, total_steps=cfg.epochs * max(1, -(-len(train_idx) // cfg.batch))
    )
    is_light = model.config.task is Task.TRAFFIC_LIGHT
    hflip = cfg.hflip and is_light
    if cfg.ood_weight < 0:
        raise ModelError(f"model {model.name}: ood_weight must be >= 0, got {cfg.ood_weight}")
    ood = cfg.ood_weight > 0 and is_light
    ood_rng = np.random.default_rng([cfg.seed, 0x00D])
    if not cfg.balance >= 0:  # NaN too
        raise ModelError(f"model {model.name}: balance must be >= 0, got {cfg.balance}")
    if cfg.select not in SELECT:
        raise ModelError(f"model {model.name}: select must be one of {', '.join(SELECT)}")
    draw = _sample_weights(y[train_idx], cfg.balance) if cfg.balance > 0 else None
    best_score, best_epoch, best_state = -1.0, 0, copy.deepcopy(model.net.state_dict())
    history: list[EpochStats] = []
    for epoch in range(1, cfg.epochs + 1):
        kl_weight = annealing_coefficient(epoch, cfg.anneal_epochs)
        model.net.train()
        total, seen = 0.0, 0
        if draw is None:
            order = torch.randperm(len(train_idx), generator=gen).numpy()
        else:
            order = torch.multinomial(draw, len(train_idx), True, generator=gen).numpy()
        for start in range(0, len(order), cfg.batch):
            idx = train_idx[order[start : start + cfg.batch]]
            x = model.to_tensor(inputs[idx])
            if hflip:
                x = _augment(x, gen)
            if ood:
                loss = _loss_with_outliers(
                    model, x, inputs[idx], onehot[idx], kl_weight, cfg, ood_rng
                )
            else:
                loss = evidential_mse_loss(dirichlet_alpha(model.net(x)), onehot[idx], kl_weight)
            opt.zero_grad(set_to_none=True)
            torch.autograd.backward(loss)
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
            seen += len(idx)
        recalibrate_batchnorm(
            model, inputs, train_idx, cfg.batch, corrupt=_seeded_corruption(cfg) if ood else None
        )
        acc, macro = _validation_scores(model, inputs, y, val_idx, cfg.batch)
        stats = EpochStats(epoch, cfg.epochs, total / max(seen, 1), acc, kl_weight)
        history.append(stats)
        if progress is not None:
            progress(stats)
        score = acc if cfg.select == "accuracy" else macro
        if score > best_score:
            best_score, best_epoch = score, epoch
            best_state = copy.deepcopy(model.net.state_dict())
    model.net.load_state_dict(best_state)
    model.net.eval()
    pred = model.predict(inputs[val_idx], batch=cfg.batch).label if len(val_idx) else y[:0]
    return TrainReport(
        model=model.name,
        accuracy=float(np.mean(pred == y[val_idx])) if len(val_idx) else float("nan"),
        per_class=class_metrics(y[val_idx], pred, names),
        n_train=len(train_idx),
        n_val=len(val_idx),
        best_epoch=best_epoch,
        seed=cfg.seed,
        history=tuple(history),
    )


def _loss_with_outliers(
    model: Model,
    x: Tensor,
    raw: np.ndarray,
    target: Tensor,
    kl_weight: float,
    cfg: TrainConfig,
    rng: np.random.Generator,
) -> Tensor:
    """The evidential loss on the batch plus `ood_weight` times the zero-evidence loss on
    corrupted copies of its first half. One forward pass for both, so that BatchNorm sees
    the same mixture here as in `recalibrate_batchnorm` and at no point normalises a batch
    of dark images by their own statistics (which would make them look ordinary)."""
    outliers = model.to_tensor(corrupt_images(raw[: max(1, len(raw) // 2)], rng))
    alpha = dirichlet_alpha(model.net(torch.cat([x, outliers])))
    clean = evidential_mse_loss(alpha[: len(x)], target, kl_weight)
    return clean + cfg.ood_weight * zero_evidence_loss(alpha[len(x) :])


def _seeded_corruption(cfg: TrainConfig) -> Callable[[np.ndarray], np.ndarray]:
    rng = np.random.default_rng([cfg.seed, 0xB17])  # the same corrupted copies every epoch
    return lambda images: corrupt_images(images[: max(1, len(images) // 2)], rng)


def recalibrate_batchnorm(
    model: Model,
    inputs: np.ndarray,
    idx: np.ndarray,
    batch: int,
    *,
    corrupt: Callable[[np.ndarray], np.ndarray] | None = None,
) -> None:
    """Recompute every BatchNorm's running statistics as exact averages over `inputs[idx]`.

    The running averages lag behind weights that move fast (one-cycle learning rate, few
    steps); on sparse rasters the lag alone drops eval-mode accuracy from 100 % to chance.
    With `corrupt`, each batch is joined by its corrupted images, the mixture trained on.
    """
    norms = [m for m in model.net.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    if not norms or not len(idx):
        return
    momenta = [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # cumulative average over the pass below
    model.net.train()
    with torch.no_grad():
        for start in range(0, len(idx), batch):
            part = inputs[idx[start : start + batch]]
            if corrupt is not None:
                part = np.concatenate([part, corrupt(part)])
            model.net(model.to_tensor(part))
    for m, momentum in zip(norms, momenta):
        m.momentum = momentum
    model.net.eval()


def _sample_weights(y: np.ndarray, balance: float) -> Tensor:
    """Per training sample, count(its class) ** -balance (torch.multinomial's weights)."""
    counts = np.bincount(y)
    return torch.from_numpy(counts[y].astype(np.float64) ** -balance)


def macro_f1(truth: np.ndarray, pred: np.ndarray) -> float:
    """Mean F1 over the classes present in truth or prediction (NaN when there are none)."""
    scores = []
    for c in np.union1d(truth, pred):
        tp = int(np.sum((pred == c) & (truth == c)))
        scores.append(2 * tp / (int(np.sum(pred == c)) + int(np.sum(truth == c))))
    return float(np.mean(scores)) if scores else float("nan")


def _validation_scores(
    model: Model, inputs: np.ndarray, y: np.ndarray, idx: np.ndarray, batch: int
) -> tuple[float, float]:
    """(accuracy, macro-F1) on the validation rows, from one pass of the model."""
    if not len(idx):
        return float("nan"), float("nan")
    pred = model.predict(inputs[idx], batch=batch).label
    return float(np.mean(pred == y[idx])), macro_f1(y[idx], pred)


def _seeded_model(name: str, config: ModelConfig | None, cfg: TrainConfig) -> Model:
    torch.manual_seed(cfg.seed)
    return create_model(name, config)


def train_light_model(
    images: np.ndarray,
    labels: np.ndarray,
    cfg: TrainConfig | None = None,
    progress: Progress | None = None,
    *,
    name: str = "tl_evidential",
    config: ModelConfig | None = None,
    groups: np.ndarray | None = None,
) -> tuple[LightModel, TrainReport]:
    """Train a traffic-light model on uint8 BGR images (n, h, w, 3); labels 1/True = red.

    Images are resized once to the model's input size, so any camera resolution works.
    """
    cfg = cfg or TrainConfig()
    previous = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        model = _seeded_model(name, config, cfg)
        if not isinstance(model, LightModel):
            raise ModelError(f"model {name!r} is not a traffic-light model")
        if images.ndim != 4 or images.dtype != np.uint8:
            raise ModelError(f"model {name}: expected uint8 images (n, h, w, 3)")
        small = resize_images(images, model.config.input_height, model.config.input_width)
        report = _fit(model, small, np.asarray(labels).astype(np.int64), cfg, progress, groups)
    finally:
        torch.set_num_threads(previous)
    return model, report


def train_behaviour_model(
    rasters: np.ndarray,
    labels: np.ndarray,
    cfg: TrainConfig | None = None,
    progress: Progress | None = None,
    *,
    name: str = "behaviour_resnext",
    config: ModelConfig | None = None,
    groups: np.ndarray | None = None,
) -> tuple[BehaviourModel, TrainReport]:
    """Train a behaviour model on rasters (n, C, H, W); labels are names or indices."""
    cfg = cfg or TrainConfig()
    previous = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        model = _seeded_model(name, config, cfg)
        if not isinstance(model, BehaviourModel):
            raise ModelError(f"model {name!r} is not a behaviour model")
        report = _fit(model, rasters, labels, cfg, progress, groups)
    finally:
        torch.set_num_threads(previous)
    return model, report
