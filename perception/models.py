"""Model wrappers: arrays in, evidential predictions out.

A `Model` owns a network and its `ModelConfig`; `predict` batches the input, applies the
model's own preprocessing (resize, normalisation) and returns plain numpy arrays.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch import Tensor, nn

from perception.config import ModelConfig, Task
from perception.density import FeatureDensity
from perception.errors import ModelError
from perception.evidential import dirichlet_alpha

LIGHT_LABELS = ("not_red", "red")


@dataclass(frozen=True)
class Prediction:
    """Per-input evidential outputs; every array has one row per input."""

    alpha: np.ndarray  # float32 (n, C), Dirichlet concentration, >= 1
    prob: np.ndarray  # float32 (n, C), expected class probability alpha / S
    aleatoric: np.ndarray  # float32 (n,), -max_c p_c, in [-1, -1/C]
    epistemic: np.ndarray  # float32 (n,), C / S, in (0, 1]
    label: np.ndarray  # int64 (n,), index into label_names
    label_names: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.label)

    def label_strings(self) -> list[str]:
        return [self.label_names[i] for i in self.label]


@dataclass(frozen=True)
class LightPrediction(Prediction):
    prob_red: np.ndarray  # float32 (n,)
    # float64 (n,): squared Mahalanobis distance of the features to the training data
    # (perception.density); NaN when the model carries no feature density
    distance: np.ndarray

    @property
    def is_red(self) -> np.ndarray:
        out: np.ndarray = self.label == self.label_names.index("red")
        return out


@dataclass(frozen=True)
class BehaviourPrediction(Prediction):
    pass


def resize_images(images_bgr: np.ndarray, height: int, width: int) -> np.ndarray:
    """uint8 (n, h, w, 3) -> uint8 (n, height, width, 3); area filter, no-op at the right size."""
    if images_bgr.shape[1:3] == (height, width):
        return images_bgr
    out = np.empty((len(images_bgr), height, width, images_bgr.shape[3]), dtype=np.uint8)
    for i, img in enumerate(images_bgr):
        out[i] = cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)
    return out


def _batches(n: int, batch: int) -> Iterator[slice]:
    for start in range(0, n, batch):
        yield slice(start, min(start + batch, n))


def _fields_of(alpha: np.ndarray) -> dict[str, np.ndarray]:
    strength = alpha.sum(axis=1, keepdims=True)
    prob = (alpha / strength).astype(np.float32)
    return {
        "alpha": alpha,
        "prob": prob,
        "aleatoric": (-prob.max(axis=1)).astype(np.float32),
        "epistemic": (alpha.shape[1] / strength[:, 0]).astype(np.float32),
        "label": prob.argmax(axis=1).astype(np.int64),
    }


class Model:
    """A network with its config; subclasses define how raw arrays become input tensors."""

    def __init__(self, net: nn.Module, config: ModelConfig) -> None:
        self.net = net
        self.config = config
        self._mean = torch.tensor(config.mean, dtype=torch.float32).view(1, -1, 1, 1)
        self._std = torch.tensor(config.std, dtype=torch.float32).view(1, -1, 1, 1)

    @property
    def name(self) -> str:
        return self.config.name

    def to_tensor(self, inputs: np.ndarray) -> Tensor:
        """Raw inputs -> normalised float (n, C, H, W). Subclasses check and reshape first."""
        raise NotImplementedError

    def normalise(self, x_unit: Tensor) -> Tensor:
        return (x_unit - self._mean) / self._std

    def alpha(self, inputs: np.ndarray, batch: int = 64) -> np.ndarray:
        """Dirichlet concentrations (n, C) for raw inputs, computed in batches."""
        if batch < 1:
            raise ModelError(f"model {self.name}: batch must be >= 1, got {batch}")
        self.net.eval()
        out = np.empty((len(inputs), self.config.n_classes), dtype=np.float32)
        with torch.inference_mode():
            for sl in _batches(len(inputs), batch):
                out[sl] = dirichlet_alpha(self.net(self.to_tensor(inputs[sl]))).numpy()
        return out

    def _fields(self, inputs: np.ndarray, batch: int) -> dict[str, np.ndarray]:
        return _fields_of(self.alpha(inputs, batch))

    def predict(self, inputs: np.ndarray, batch: int = 64) -> Prediction:
        return Prediction(label_names=self.config.label_names, **self._fields(inputs, batch))


class LightModel(Model):
    """Front-camera BGR uint8 images (n, h, w, 3) of any size -> red / not red.

    `density` (set by the registry when the weights come with one) adds the feature distance
    to each prediction; it needs a network with an `embed` method (LightNet has one).
    """

    def __init__(self, net: nn.Module, config: ModelConfig) -> None:
        if "red" not in config.label_names:
            raise ModelError(
                f"model {config.name}: a traffic-light model needs a 'red' label, "
                f"has {list(config.label_names)}"
            )
        super().__init__(net, config)
        self.density: FeatureDensity | None = None

    def embeddings(self, inputs: np.ndarray, batch: int = 64) -> np.ndarray:
        """The pooled features (n, D) of the network's `embed`, computed in batches."""
        embed = getattr(self.net, "embed", None)
        if embed is None:
            raise ModelError(f"model {self.name}: its network has no embed() for features")
        if batch < 1:
            raise ModelError(f"model {self.name}: batch must be >= 1, got {batch}")
        self.net.eval()
        parts = []
        with torch.inference_mode():
            for sl in _batches(len(inputs), batch):
                parts.append(embed(self.to_tensor(inputs[sl])).numpy())
        return np.concatenate(parts) if parts else np.zeros((0, 0), np.float32)

    def alpha_and_distance(
        self, inputs: np.ndarray, batch: int = 64
    ) -> tuple[np.ndarray, np.ndarray]:
        """Dirichlet alphas (n, C) and feature distances (n,), one forward pass for both."""
        if self.density is None or not hasattr(self.net, "embed"):
            return self.alpha(inputs, batch), np.full(len(inputs), np.nan)
        if batch < 1:
            raise ModelError(f"model {self.name}: batch must be >= 1, got {batch}")
        self.net.eval()
        alpha = np.empty((len(inputs), self.config.n_classes), dtype=np.float32)
        dist = np.empty(len(inputs), dtype=np.float64)
        embed: Callable[[Tensor], Tensor] = self.net.embed  # type: ignore[assignment]
        head: Callable[[Tensor], Tensor] = self.net.head  # type: ignore[assignment]
        with torch.inference_mode():
            for sl in _batches(len(inputs), batch):
                feats = embed(self.to_tensor(inputs[sl]))
                alpha[sl] = dirichlet_alpha(head(feats)).numpy()
                dist[sl] = self.density.distance(feats.numpy())
        return alpha, dist

    def to_tensor(self, inputs: np.ndarray) -> Tensor:
        if inputs.ndim != 4 or inputs.shape[3] != 3 or inputs.dtype != np.uint8:
            raise ModelError(
                f"model {self.name}: expected uint8 BGR images (n, h, w, 3), "
                f"got {inputs.dtype} {inputs.shape}"
            )
        small = resize_images(inputs, self.config.input_height, self.config.input_width)
        x = torch.from_numpy(np.ascontiguousarray(small)).permute(0, 3, 1, 2).float()
        return self.normalise(x * (1.0 / 255.0))

    def predict(self, inputs: np.ndarray, batch: int = 64) -> LightPrediction:
        alpha, distance = self.alpha_and_distance(inputs, batch)
        values = _fields_of(alpha)
        red = self.config.label_names.index("red")
        return LightPrediction(
            label_names=self.config.label_names,
            prob_red=values["prob"][:, red],
            distance=distance,
            **values,
        )


class BehaviourModel(Model):
    """Bird's-eye rasters (n, C, H, W), uint8 0..255 or float 0..1 -> behaviour class."""

    def to_tensor(self, inputs: np.ndarray) -> Tensor:
        cfg = self.config
        expected = (cfg.input_channels, cfg.input_height, cfg.input_width)
        if inputs.ndim != 4 or inputs.shape[1:] != expected:
            raise ModelError(
                f"model {self.name}: expected rasters (n, {', '.join(map(str, expected))}), "
                f"got {inputs.shape}"
            )
        x = torch.from_numpy(np.ascontiguousarray(inputs)).float()
        if inputs.dtype == np.uint8:
            x = x * (1.0 / 255.0)
        return self.normalise(x)

    def predict(self, inputs: np.ndarray, batch: int = 64) -> BehaviourPrediction:
        return BehaviourPrediction(
            label_names=self.config.label_names, **self._fields(inputs, batch)
        )


# wrapper classes of tasks defined in their own modules (perception.bev registers its own on
# import; perception.zoo imports it before any model is built), so this module imports none
WRAPPERS: dict[Task, type[Model]] = {}


def wrap(net: nn.Module, config: ModelConfig) -> Model:
    """The wrapper class that fits the config's task."""
    if config.task is Task.TRAFFIC_LIGHT:
        return LightModel(net, config)
    if config.task in WRAPPERS:
        return WRAPPERS[config.task](net, config)
    return BehaviourModel(net, config)


def set_threads(n: int) -> None:
    """Torch CPU threads for inference (audit/ may not import torch itself).

    On an oversubscribed CPU two threads wait on each other at every op: with 2 cores
    shared by other work, 1 thread ran the light model 2.6x faster than 2 (bench_perception).
    """
    if n < 1:
        raise ModelError(f"threads must be >= 1, got {n}")
    torch.set_num_threads(n)
