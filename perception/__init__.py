"""Offline perception: arrays in, predictions out. The only code that imports torch.

from perception import load_light_model
pred = load_light_model("tl_evidential").predict(images_bgr)   # LightPrediction

The names below are imported on first use (PEP 562), so `import perception.train_config` or
`from perception.errors import ModelError` does not pay for torch (about 2 s); the registry
registers the shipped models (perception.zoo) before its first lookup.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the same names, eagerly, for type checkers
    from perception.calibration import calibrated_threshold, uncertainty_calibration
    from perception.config import ModelConfig, Task
    from perception.density import FeatureDensity
    from perception.errors import ModelError
    from perception.models import (
        BehaviourModel,
        BehaviourPrediction,
        LightModel,
        LightPrediction,
        Model,
        Prediction,
        resize_images,
        set_threads,
    )
    from perception.registry import (
        create_model,
        default_config,
        list_models,
        load_behaviour_model,
        load_light_model,
        load_model,
        register_model,
        save_density,
        save_model,
    )

_WHERE = {
    "calibrated_threshold": "calibration",
    "uncertainty_calibration": "calibration",
    "ModelConfig": "config",
    "Task": "config",
    "FeatureDensity": "density",
    "ModelError": "errors",
    **dict.fromkeys(
        (
            "BehaviourModel",
            "BehaviourPrediction",
            "LightModel",
            "LightPrediction",
            "Model",
            "Prediction",
            "resize_images",
            "set_threads",
        ),
        "models",
    ),
    **dict.fromkeys(
        (
            "create_model",
            "default_config",
            "list_models",
            "load_behaviour_model",
            "load_light_model",
            "load_model",
            "register_model",
            "save_density",
            "save_model",
        ),
        "registry",
    ),
}

__all__ = [
    "BehaviourModel",
    "BehaviourPrediction",
    "FeatureDensity",
    "LightModel",
    "LightPrediction",
    "Model",
    "ModelConfig",
    "ModelError",
    "Prediction",
    "Task",
    "calibrated_threshold",
    "create_model",
    "default_config",
    "list_models",
    "load_behaviour_model",
    "load_light_model",
    "load_model",
    "register_model",
    "resize_images",
    "save_density",
    "save_model",
    "set_threads",
    "uncertainty_calibration",
]


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'perception' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"perception.{module}"), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_WHERE})
