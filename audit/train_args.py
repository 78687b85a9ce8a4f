"""The options of `audit train`, without torch: building the CLI must not import it (about
2 s on every `audit` command); `audit/cli/train.py` registers the command with these.
The defaults are `perception.train_config.TrainConfig`'s, read from that torch-free module."""

from __future__ import annotations

import argparse
from pathlib import Path

from perception.train_config import SELECT, TrainConfig  # torch-free (perception imports lazily)

TRAIN_HELP = "Train a perception model on generated bags (weights + JSON config)."

BEHAVIOUR_LABELS = ("auto", "truth", "trajectory")  # audit.train: where behaviour labels come from


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    d = TrainConfig()
    p.add_argument("model", help="registered model name (see `audit list-models`)")
    p.add_argument("--bags", nargs="+", type=Path, required=True, help="training logs")
    p.add_argument("--out", type=Path, default=None, help="folder (default perception/weights)")
    p.add_argument("--epochs", type=int, default=d.epochs, help="default %(default)s")
    p.add_argument("--seed", type=int, default=d.seed, help="same seed, same weights")
    p.add_argument("--batch", type=int, default=d.batch, help="default %(default)s")
    p.add_argument("--lr", type=float, default=d.lr, help="peak one-cycle rate")
    p.add_argument(
        "--anneal-epochs",
        type=int,
        default=d.anneal_epochs,
        help="epochs over which the KL weight grows to 1 (lambda_t = min(1, t / T))",
    )
    p.add_argument("--stride", type=int, default=1, help="use every Nth camera frame")
    p.add_argument(
        "--ood-weight",
        type=float,
        default=d.ood_weight,
        help="traffic-light models: weight of the zero-evidence loss on corrupted copies of "
        "the training images (outlier exposure; default %(default)s, off)",
    )
    p.add_argument(
        "--balance",
        type=float,
        default=d.balance,
        help="class-balanced batches: a sample of class c is drawn with weight "
        "count(c) ** -BALANCE (1: every class equally often; default %(default)s: a shuffle)",
    )
    p.add_argument(
        "--select",
        choices=SELECT,
        default=d.select,
        help="keep the epoch best on this validation score (default %(default)s; macro_f1 "
        "when one class dominates, as lane_follow does for behaviour)",
    )
    p.add_argument(
        "--labels",
        choices=BEHAVIOUR_LABELS,
        default="auto",
        help="behaviour models: label rasters with the simulator's answer key "
        "(<stem>.behaviours.csv, 'truth') or the trajectory events ('trajectory'); "
        "'auto' (default) takes the answer key where a log has one",
    )
    p.add_argument("--threads", type=int, default=d.threads, help="torch CPU threads (default 2)")
