"""The models the project ships: (default config, network builder) pairs, plain data that
`perception.registry` registers by name (`audit list-models`)."""

from __future__ import annotations

from collections.abc import Callable

from torch import nn

from perception.bev import BEV_LABELS, build_lss
from perception.config import ModelConfig, Task
from perception.models import LIGHT_LABELS
from perception.nets import CompactResNeXt, LightNet
from perception.raster import RASTER_CHANNELS, RASTER_SIZE_PX

# The paper's six event classes (datalog.vocab.Behaviour values; perception imports no project
# package, so the names are repeated here and travel in each model's config).
BEHAVIOUR_LABELS = (
    "change_lane_left",
    "change_lane_right",
    "turn_left",
    "turn_right",
    "straight",
    "lane_follow",
)


NetBuilder = Callable[[ModelConfig], nn.Module]


def _int(cfg: ModelConfig, key: str, default: int) -> int:
    return int(cfg.arch.get(key, default))


TL_EVIDENTIAL = ModelConfig(
    name="tl_evidential",
    task=Task.TRAFFIC_LIGHT,
    input_channels=3,
    input_height=96,
    input_width=128,
    mean=(0.45, 0.45, 0.45),  # BGR order, like the camera images
    std=(0.25, 0.25, 0.25),
    label_names=LIGHT_LABELS,
    arch={"net": "LightNet", "width": 16, "color": "bgr"},
)


def tl_evidential(cfg: ModelConfig) -> nn.Module:
    return LightNet(cfg.input_channels, cfg.n_classes, width=_int(cfg, "width", 16))


BEHAVIOUR_RESNEXT = ModelConfig(
    name="behaviour_resnext",
    task=Task.BEHAVIOUR,
    input_channels=len(RASTER_CHANNELS),
    input_height=RASTER_SIZE_PX,
    input_width=RASTER_SIZE_PX,
    mean=(0.0,) * len(RASTER_CHANNELS),
    std=(1.0,) * len(RASTER_CHANNELS),
    label_names=BEHAVIOUR_LABELS,
    arch={
        "net": "CompactResNeXt",
        "stem_width": 32,
        "stages": 3,
        "blocks_per_stage": 1,
        "cardinality": 8,
        "channels": ",".join(RASTER_CHANNELS),
        "resolution_m": 0.5,
    },
)


def behaviour_resnext(cfg: ModelConfig) -> nn.Module:
    return CompactResNeXt(
        cfg.input_channels,
        cfg.n_classes,
        stem_width=_int(cfg, "stem_width", 32),
        stages=_int(cfg, "stages", 3),
        blocks_per_stage=_int(cfg, "blocks_per_stage", 1),
        cardinality=_int(cfg, "cardinality", 8),
    )


# the paper's surround rig (audit.sim.surround): name:yaw in degrees, 90 deg FOV at 128x96
BEV_LSS = ModelConfig(
    name="bev_lss",
    task=Task.BEV,
    input_channels=3,
    input_height=96,
    input_width=128,
    mean=(0.45, 0.45, 0.45),  # BGR order, like the camera images
    std=(0.25, 0.25, 0.25),
    label_names=BEV_LABELS,
    arch={
        "net": "LiftSplatShoot",
        "cameras": "back_right:-120,front_right:-60,front:0,front_left:60,back_left:120,back:180",
        "f_px": 64.0,
        "cx": 64.0,
        "cy": 48.0,
        "mount_height_m": 1.8,
        "depth_min_m": 2.0,
        "depth_max_m": 50.0,
        "depth_bins": 16,
        "cells": 200,
        "cell_m": 0.5,
        "stride": 8,
        "enc_width": 16,
        "context": 16,
        "bev_width": 24,
        "color": "bgr",
    },
)


# the shipped models, in the order they are registered
SHIPPED: tuple[tuple[ModelConfig, NetBuilder], ...] = (
    (TL_EVIDENTIAL, tl_evidential),
    (BEHAVIOUR_RESNEXT, behaviour_resnext),
    (BEV_LSS, build_lss),
)
