"""A model's config: everything needed to rebuild and feed it, stored as JSON beside the weights.

The config travels with the weights (timm's `PretrainedCfg`): input size, normalisation,
label names, architecture parameters, how it was trained, and the sha256 of the weights file
that `load_model` checks before it trusts the file.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from enum import StrEnum
from pathlib import Path
from typing import Any

from perception.errors import ModelError

CONFIG_VERSION = 1


class Task(StrEnum):
    TRAFFIC_LIGHT = "traffic_light"  # front-camera image -> red / not red
    BEHAVIOUR = "behaviour"  # bird's-eye raster around a vehicle -> behaviour class
    BEV = "bev"  # six surround images -> a bird's-eye class grid (perception.bev)


ArchValue = int | float | str | bool


@dataclass(frozen=True)
class ModelConfig:
    name: str
    task: Task
    input_channels: int
    input_height: int
    input_width: int
    mean: tuple[float, ...]  # per input channel, on the 0..1 scale
    std: tuple[float, ...]
    label_names: tuple[str, ...]
    arch: Mapping[str, ArchValue] = field(default_factory=dict)
    weights_file: str = ""  # file name beside the JSON, e.g. "tl_evidential.pt"
    weights_sha256: str = ""
    training_command: str = ""
    metrics: Mapping[str, Any] = field(default_factory=dict)  # validation report
    version: int = CONFIG_VERSION

    @property
    def n_classes(self) -> int:
        return len(self.label_names)

    def with_training(
        self, weights_file: str, sha256: str, command: str, metrics: Mapping[str, Any]
    ) -> ModelConfig:
        return replace(
            self,
            weights_file=weights_file,
            weights_sha256=sha256,
            training_command=command,
            metrics=dict(metrics),
        )

    def to_json(self) -> str:
        data = asdict(self)
        data["task"] = self.task.value
        data["arch"] = dict(self.arch)
        data["metrics"] = dict(self.metrics)
        return json.dumps(data, indent=2, sort_keys=True) + "\n"


def config_from_json(text: str, where: str) -> ModelConfig:
    """Parse a model's JSON config; an unknown or missing key is a ModelError naming it."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise ModelError(f"{where}: not valid JSON ({err})") from err
    if not isinstance(data, dict):
        raise ModelError(f"{where}: expected a JSON object")
    known = {f.name for f in fields(ModelConfig)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ModelError(f"{where}: unknown key {unknown[0]!r}; known keys: {', '.join(known)}")
    if data.get("version", CONFIG_VERSION) != CONFIG_VERSION:
        raise ModelError(f"{where}: config version {data['version']!r} is not {CONFIG_VERSION}")
    try:
        cfg = ModelConfig(
            name=str(data["name"]),
            task=Task(data["task"]),
            input_channels=int(data["input_channels"]),
            input_height=int(data["input_height"]),
            input_width=int(data["input_width"]),
            mean=tuple(float(v) for v in data["mean"]),
            std=tuple(float(v) for v in data["std"]),
            label_names=tuple(str(v) for v in data["label_names"]),
            arch=dict(data.get("arch", {})),
            weights_file=str(data.get("weights_file", "")),
            weights_sha256=str(data.get("weights_sha256", "")),
            training_command=str(data.get("training_command", "")),
            metrics=dict(data.get("metrics", {})),
        )
    except KeyError as err:
        raise ModelError(f"{where}: missing key {err.args[0]!r}") from err
    except (TypeError, ValueError) as err:
        raise ModelError(f"{where}: malformed value ({err})") from err
    if not len(cfg.mean) == len(cfg.std) == cfg.input_channels:
        raise ModelError(
            f"{where}: mean and std need one value per input channel ({cfg.input_channels}), "
            f"got {len(cfg.mean)} and {len(cfg.std)}"
        )
    return cfg


def read_config(path: Path) -> ModelConfig:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ModelError(f"{path}: model config not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ModelError(f"{path}: cannot read model config ({err})") from err
    return config_from_json(text, str(path))
