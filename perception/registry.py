"""Models by name: a builder per name, registered with a decorator that rejects duplicates.

The shipped models are data (`perception.zoo.SHIPPED`), registered here on import; the
weights files they load from are `perception.weights`' work.
"""

from __future__ import annotations

from collections.abc import Callable

from perception.config import ModelConfig
from perception.errors import ModelError
from perception.models import Model, wrap
from perception.zoo import SHIPPED, NetBuilder

_REGISTRY: dict[str, tuple[ModelConfig, NetBuilder]] = {}


def register_model(default: ModelConfig) -> Callable[[NetBuilder], NetBuilder]:
    """Register a network builder under `default.name`; a duplicate name is an error."""

    def deco(builder: NetBuilder) -> NetBuilder:
        if default.name in _REGISTRY:
            raise ModelError(f"duplicate model name {default.name!r}")
        _REGISTRY[default.name] = (default, builder)
        return builder

    return deco


for _default, _builder in SHIPPED:  # the shipped models, before any lookup
    register_model(_default)(_builder)


def list_models() -> list[str]:
    return sorted(_REGISTRY)


def registered(name: str) -> tuple[ModelConfig, NetBuilder]:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ModelError(
            f"unknown model {name!r}; registered: {', '.join(list_models())}"
        ) from None


def default_config(name: str) -> ModelConfig:
    return registered(name)[0]


def create_model(name: str, config: ModelConfig | None = None) -> Model:
    """A freshly initialised (untrained) model; seed torch first for a reproducible init."""
    default, builder = registered(name)
    cfg = config or default
    if cfg.task is not default.task:
        raise ModelError(f"model {name!r} is a {default.task} model, config says {cfg.task}")
    return wrap(builder(cfg), cfg)
