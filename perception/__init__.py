"""Offline perception: arrays in, predictions out. The only code that imports torch.

from perception import load_light_model
pred = load_light_model("tl_evidential").predict(images_bgr)   # LightPrediction
"""

from __future__ import annotations

from perception import zoo as _zoo  # noqa: F401  (registers the shipped models)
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
