"""The weights files of the models: `perception/weights/` holds `<name>.pt` beside
`<name>.json` (the `ModelConfig`, with the sha256 of the weights file) and, for a light model,
`<name>.density.npz`. `load_model` reads the JSON, builds the network it describes
(`perception.registry`), checks the sha256 and loads the state dict on the CPU with
`torch.load(weights_only=True)`, so a weights file can never run code.
"""

from __future__ import annotations

import hashlib
import io
import os
import pickle
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from perception.config import ModelConfig, read_config
from perception.density import FeatureDensity, density_sha256, read_density
from perception.errors import ModelError
from perception.models import BehaviourModel, LightModel, Model, wrap
from perception.registry import registered

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"


def weights_paths(name: str, weights_dir: Path | None = None) -> tuple[Path, Path]:
    """(config JSON, weights file) of a model in `weights_dir` (default perception/weights/)."""
    folder = WEIGHTS_DIR if weights_dir is None else Path(weights_dir)
    return folder / f"{name}.json", folder / f"{name}.pt"


def sha256_of(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _read_weights(path: Path, expected_sha256: str) -> dict[str, torch.Tensor]:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ModelError(f"{path}: weights file not found (train it with `audit train`)") from None
    except OSError as err:
        raise ModelError(f"{path}: cannot read weights ({err})") from err
    actual = sha256_of(data)
    if not expected_sha256:
        raise ModelError(f"{path}: its config records no sha256; refusing unverified weights")
    if actual != expected_sha256:
        raise ModelError(
            f"{path}: sha256 {actual[:12]}... does not match the config's "
            f"{expected_sha256[:12]}... (corrupt or replaced file)"
        )
    try:
        state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except (RuntimeError, pickle.UnpicklingError, EOFError, ValueError) as err:
        raise ModelError(f"{path}: not a loadable state dict ({_load_reason(err)})") from err
    if not isinstance(state, dict):
        raise ModelError(f"{path}: expected a state dict, got {type(state).__name__}")
    return state


def _load_reason(err: BaseException) -> str:
    """torch.load's reason in one line: its weights-only refusal is a page of advice around
    one clause (`WeightsUnpickler error: Unsupported operand 149`)."""
    text = str(err)
    marker = "WeightsUnpickler error:"
    if marker in text:
        reason = text.split(marker, 1)[1].split("Check the documentation", 1)[0]
        return "refused by the weights-only loader: " + " ".join(reason.split())
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[0] if lines else type(err).__name__


def load_model(name: str, weights_dir: Path | None = None) -> Model:
    """The trained model `name`, its config read from the JSON beside the weights."""
    default, builder = registered(name)
    json_path, _ = weights_paths(name, weights_dir)
    cfg = read_config(json_path)
    if cfg.name != name or cfg.task is not default.task:
        raise ModelError(
            f"{json_path}: describes {cfg.task} model {cfg.name!r}, not {default.task} {name!r}"
        )
    weights = json_path.parent / (cfg.weights_file or f"{name}.pt")
    state = _read_weights(weights, cfg.weights_sha256)
    try:
        net = builder(cfg)
    except (TypeError, ValueError, RuntimeError) as err:  # arch values the builder rejects
        raise ModelError(f"{json_path}: cannot build the network it describes ({err})") from err
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as err:
        first = str(err).splitlines()[0]
        raise ModelError(f"{weights}: weights do not fit the config's network ({first})") from err
    net.eval()
    model = wrap(net, cfg)
    if isinstance(model, LightModel):
        model.density = _density_of(cfg, json_path.parent)
        head = getattr(net, "head", None)
        width = model.density.means.shape[1] if model.density is not None else None
        if isinstance(head, nn.Linear) and width is not None and width != head.in_features:
            raise ModelError(
                f"{json_path}: its feature density has {width} features, the network "
                f"{head.in_features} (a density from another model?)"
            )
    return model


DENSITY_KEY = "density"  # metrics entry: {"file": "<name>.density.npz", "sha256": ...}


def _density_of(cfg: ModelConfig, folder: Path) -> FeatureDensity | None:
    entry = cfg.metrics.get(DENSITY_KEY)
    if entry is None:
        return None
    if not isinstance(entry, dict) or not {"file", "sha256"} <= set(entry):
        raise ModelError(f"{folder / (cfg.name + '.json')}: malformed 'density' entry")
    return read_density(folder / str(entry["file"]), str(entry["sha256"]))


def save_density(
    density: FeatureDensity, name: str, weights_dir: Path | None = None
) -> dict[str, str]:
    """Write `<name>.density.npz` beside the weights; returns the JSON entry that names it."""
    json_path, _ = weights_paths(name, weights_dir)
    path = json_path.with_name(f"{name}.density.npz")
    data = density.to_bytes()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_atomic(path, data)
    except OSError as err:
        raise ModelError(f"{path}: cannot write the feature density ({err})") from err
    return {"file": path.name, "sha256": density_sha256(data)}


def load_light_model(name: str, weights_dir: Path | None = None) -> LightModel:
    model = load_model(name, weights_dir)
    if not isinstance(model, LightModel):
        raise ModelError(f"model {name!r} is not a traffic-light model")
    return model


def load_behaviour_model(name: str, weights_dir: Path | None = None) -> BehaviourModel:
    model = load_model(name, weights_dir)
    if not isinstance(model, BehaviourModel):
        raise ModelError(f"model {name!r} is not a behaviour model")
    return model


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; weights are shipped files, not secrets
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_model(
    model: Model,
    weights_dir: Path | None = None,
    *,
    training_command: str = "",
    metrics: Mapping[str, Any] | None = None,
) -> Path:
    """Write `<name>.pt` and `<name>.json` (with the weights' sha256); returns the JSON path."""
    json_path, pt_path = weights_paths(model.name, weights_dir)
    try:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        state = {k: v.detach().cpu().clone() for k, v in model.net.state_dict().items()}
        torch.save(state, buf)
        data = buf.getvalue()
        cfg = model.config.with_training(
            pt_path.name, sha256_of(data), training_command, metrics or {}
        )
        _write_atomic(pt_path, data)
        _write_atomic(json_path, cfg.to_json().encode("utf-8"))
    except OSError as err:
        raise ModelError(f"{json_path.parent}: cannot write model files ({err})") from err
    model.config = cfg
    return json_path
