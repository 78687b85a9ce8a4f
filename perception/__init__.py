"""Offline perception: arrays in, predictions out. The only code that imports torch.

from perception import load_light_model
pred = load_light_model("tl_evidential").predict(images_bgr)   # LightPrediction

The public names are listed once, in `_PUBLIC` (module -> names); they are imported on first
use (PEP 562), so `import perception.train_config` or `from perception.errors import
ModelError` does not pay for torch (about 2 s). The block for type checkers repeats them as
imports, and tests/test_layers.py checks that it says the same as `_PUBLIC`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_PUBLIC: dict[str, tuple[str, ...]] = {
    "calibration": ("calibrated_threshold", "uncertainty_calibration"),
    "config": ("ModelConfig", "Task"),
    "density": ("FeatureDensity",),
    "errors": ("ModelError",),
    "models": (
        "BehaviourModel",
        "BehaviourPrediction",
        "LightModel",
        "LightPrediction",
        "Model",
        "Prediction",
        "resize_images",
        "set_threads",
    ),
    "registry": ("create_model", "default_config", "list_models", "register_model"),
    "weights": (
        "load_behaviour_model",
        "load_light_model",
        "load_model",
        "save_density",
        "save_model",
    ),
}

if TYPE_CHECKING:  # the same names, eagerly, for type checkers (`X as X`: re-exported)
    from perception.calibration import calibrated_threshold as calibrated_threshold
    from perception.calibration import uncertainty_calibration as uncertainty_calibration
    from perception.config import ModelConfig as ModelConfig
    from perception.config import Task as Task
    from perception.density import (
        FeatureDensity as FeatureDensity,
    )
    from perception.errors import (
        ModelError as ModelError,
    )
    from perception.models import BehaviourModel as BehaviourModel
    from perception.models import BehaviourPrediction as BehaviourPrediction
    from perception.models import LightModel as LightModel
    from perception.models import LightPrediction as LightPrediction
    from perception.models import Model as Model
    from perception.models import Prediction as Prediction
    from perception.models import resize_images as resize_images
    from perception.models import set_threads as set_threads
    from perception.registry import create_model as create_model
    from perception.registry import default_config as default_config
    from perception.registry import list_models as list_models
    from perception.registry import register_model as register_model
    from perception.weights import load_behaviour_model as load_behaviour_model
    from perception.weights import load_light_model as load_light_model
    from perception.weights import load_model as load_model
    from perception.weights import save_density as save_density
    from perception.weights import save_model as save_model

_WHERE = {name: module for module, names in _PUBLIC.items() for name in names}
__all__ = sorted(_WHERE)

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'perception' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"perception.{module}"), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_WHERE})
