"""The training options, without torch: `audit train`'s command line is built from these, and
building the CLI must not import torch (perception/__init__.py imports lazily)."""

from __future__ import annotations

from dataclasses import dataclass

SELECT = ("accuracy", "macro_f1")  # TrainConfig.select


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 12
    batch: int = 64
    lr: float = 2e-3
    weight_decay: float = 1e-4
    anneal_epochs: int = 10  # T of lambda_t = min(1, t / T)
    val_fraction: float = 0.2
    seed: int = 0
    threads: int = 2
    hflip: bool = True  # mirror augmentation; never for behaviour (it swaps left and right)
    # Outlier exposure (traffic-light models only): each batch also carries corrupted copies
    # of half its images (`corrupt_images`) whose target is zero evidence, weighted by this.
    # 0 trains exactly as before.
    ood_weight: float = 0.0
    # Class-balanced batches: each epoch draws len(train) samples with replacement, a sample
    # of class c with weight count(c) ** -balance (1: every class equally often; 0.5: the
    # square root). 0 is a plain shuffle, as before.
    balance: float = 0.0
    # Which epoch's weights are kept: "accuracy" or "macro_f1" on the validation split (the
    # mean F1 over the classes present there; what matters when one class dominates).
    select: str = "accuracy"
