"""`audit train MODEL --bags ...`: registers the training command (audit/train.py does the work)."""

from __future__ import annotations

import argparse

from audit.cli.registry import command
from audit.train_args import TRAIN_HELP, add_train_arguments

_EPILOG = """\
examples:
  audit simulate --scenario intersection --seed 101 --duration 120 --out train/a.bag
  audit train tl_evidential --bags train/*.bag --epochs 8
  audit train behaviour_resnext --bags train/*.bag --out my_weights/

Labels come from the ground-truth topics (/ground_truth/traffic_light, the tracks' own
trajectories for behaviour); the weights and their JSON config (input size, normalisation,
labels, sha256, this command, validation metrics) are written together. A traffic-light model
also gets its feature density (<name>.density.npz) and, in the JSON, the calibration of its
uncertainty on the held-out frames ([invoke] threshold = "calibrated" reads it).
"""


def _setup(p: argparse.ArgumentParser) -> None:
    add_train_arguments(p)
    p.epilog = _EPILOG


@command("train", TRAIN_HELP, _setup)
def train(args: argparse.Namespace) -> int:
    from audit.train import run_train  # torch: only when training

    return run_train(args)
