"""Training the bird's-eye model on arrays: the evidential loss per cell, annealed KL, class
weights (vehicle cells are one in a hundred), whole blocks of frames held out for validation,
IoU per class, and the static threshold of the epistemic uncertainty ahead.

Deterministic for a seed on the CPU, as perception.train: seeded init, split and batch order,
a fixed thread count.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch

from perception.bev import BevModel, uncertainty_ahead
from perception.errors import ModelError
from perception.evidential import annealing_coefficient, dirichlet_alpha, kl_to_uniform
from perception.registry import create_model
from perception.train import split_indices
from perception.train_config import TrainConfig

# per-class weight of a cell in the loss (other, drivable area, lane marking, vehicle)
CLASS_WEIGHTS = (1.0, 1.0, 2.0, 8.0)
THRESHOLD_QUANTILE = 0.99  # the static threshold: this quantile on validation frames
THRESHOLD_KEY = "uncertainty_ahead"


@dataclass(frozen=True)
class BevEpoch:
    epoch: int
    epochs: int
    train_loss: float
    val_iou: dict[str, float]
    kl_weight: float


@dataclass(frozen=True)
class BevReport:
    model: str
    iou: dict[str, float]  # on the validation frames, with the kept weights
    n_train: int
    n_val: int
    best_epoch: int
    seed: int
    threshold: dict[str, Any]
    history: tuple[BevEpoch, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def iou_per_class(truth: np.ndarray, pred: np.ndarray, names: tuple[str, ...]) -> dict[str, float]:
    out = {}
    for i, name in enumerate(names):
        t, p = truth == i, pred == i
        union = int(np.sum(t | p))
        out[name] = float(np.sum(t & p) / union) if union else float("nan")
    return out


def evidential_grid_loss(
    alpha: torch.Tensor, target: torch.Tensor, weights: torch.Tensor, kl_weight: float
) -> torch.Tensor:
    """perception.evidential's objective per cell; alpha (B, K, H, W), target (B, H, W)."""
    k = alpha.shape[1]
    a = alpha.permute(0, 2, 3, 1).reshape(-1, k)
    y = torch.nn.functional.one_hot(target.reshape(-1).long(), k).float()
    strength = a.sum(dim=1, keepdim=True)
    p = a / strength
    err = ((y - p) ** 2).sum(dim=1) + (p * (1 - p) / (strength + 1)).sum(dim=1)
    kl = kl_to_uniform(y + (1 - y) * a)
    w = weights[target.reshape(-1).long()]
    return ((err + kl_weight * kl) * w).sum() / w.sum()


def train_bev_model(
    images: np.ndarray,
    grids: np.ndarray,
    train: TrainConfig,
    progress: Callable[[BevEpoch], None] | None = None,
    *,
    name: str = "bev_lss",
    groups: np.ndarray | None = None,
) -> tuple[BevModel, BevReport]:
    """Train on surround images (n, cameras, h, w, 3) and truth grids (n, cells, cells)."""
    if len(images) != len(grids) or len(images) < 2:
        raise ModelError(f"{name}: need at least 2 frames with truth, got {len(images)}")
    torch.manual_seed(train.seed)
    torch.set_num_threads(train.threads)
    model = create_model(name)
    if not isinstance(model, BevModel):
        raise ModelError(f"model {name!r} is not a bird's-eye model")
    names = model.config.label_names
    if grids.shape[1:] != (model.cells, model.cells) or int(grids.max()) >= len(names):
        raise ModelError(
            f"{name}: truth grids {grids.shape[1:]} with codes up to {int(grids.max())} do not "
            f"fit the model's {model.cells}x{model.cells} grid of {len(names)} classes"
        )
    fit, val = split_indices(len(images), train.val_fraction, train.seed, groups)
    if not len(fit) or not len(val):
        raise ModelError(f"{name}: too few frames to hold some out ({len(images)})")
    net = model.net
    opt = torch.optim.AdamW(net.parameters(), lr=train.lr, weight_decay=train.weight_decay)
    steps = train.epochs * ((len(fit) + train.batch - 1) // train.batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=train.lr, total_steps=max(1, steps))
    weights = torch.tensor(CLASS_WEIGHTS[: len(names)], dtype=torch.float32)
    rng = np.random.default_rng(train.seed)
    best: tuple[float, int, dict[str, Any]] = (-1.0, 0, {})
    history = []
    for epoch in range(1, train.epochs + 1):
        kl_w = annealing_coefficient(epoch, train.anneal_epochs)
        net.train()
        total, seen = 0.0, 0
        order = fit[rng.permutation(len(fit))]
        for start in range(0, len(order), train.batch):
            rows = np.sort(order[start : start + train.batch])
            x = model.to_tensor(images[rows])
            y = torch.from_numpy(grids[rows].astype(np.int64))
            loss = evidential_grid_loss(dirichlet_alpha(net(x)), y, weights, kl_w)
            opt.zero_grad()
            torch.autograd.backward(loss)
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(rows)
            seen += len(rows)
        pred = model.predict(images[val], batch=train.batch)
        ious = iou_per_class(grids[val], pred.label, names)
        stats = BevEpoch(epoch, train.epochs, total / max(1, seen), ious, kl_w)
        history.append(stats)
        if progress:
            progress(stats)
        score = ious.get("vehicle", float("nan"))
        score = -0.5 if score != score else score
        if score > best[0]:
            best = (score, epoch, copy.deepcopy(net.state_dict()))
    net.load_state_dict(best[2])
    net.eval()
    pred = model.predict(images[val], batch=train.batch)
    ious = iou_per_class(grids[val], pred.label, names)
    ahead = uncertainty_ahead(pred.epistemic, model.cell_m)
    threshold = {
        "quantile": THRESHOLD_QUANTILE,
        "value": float(np.quantile(ahead, THRESHOLD_QUANTILE)),
        "mean": float(ahead.mean()),
        "frames": len(ahead),
    }
    report = BevReport(
        name, ious, len(fit), len(val), best[1], train.seed, threshold, tuple(history)
    )
    return model, report
