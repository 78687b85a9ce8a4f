"""Who drives: vehicle classes and sizes, driver models, the ego's style, as SUMO vTypes.

The default world keeps the two fixed types defined through libsumo (`world.VEHICLE_TYPES`).
Any other vehicle mix, driver model or ego style is drawn here from its own generator
(`np.random.default_rng([seed, 17])`, so the world's own draws are untouched) and handed to
SUMO as an additional file of vTypes, one per background vehicle: SUMO cannot switch a type's
car-following model through TraCI.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from audit.sim.config import DriverModel, EgoStyle, SimConfig, parse_mix

CLS_CAR = 6  # derived_object_msgs classification codes (as world.py)
CLS_TRUCK = 7


@dataclass(frozen=True)
class VehicleClass:
    name: str
    classification: int
    length_m: tuple[float, float]
    width_m: tuple[float, float]
    height_m: tuple[float, float]
    accel_mps2: tuple[float, float]
    max_speed_mps: float | None  # None: SUMO's default


VEHICLE_CLASSES: dict[str, VehicleClass] = {
    "car": VehicleClass("car", CLS_CAR, (3.5, 5.0), (1.6, 1.9), (1.4, 1.6), (2.2, 3.0), None),
    "van": VehicleClass("van", CLS_CAR, (5.0, 6.5), (1.9, 2.1), (1.9, 2.6), (1.8, 2.6), None),
    "truck": VehicleClass(
        "truck", CLS_TRUCK, (7.0, 12.0), (2.4, 2.55), (3.0, 3.8), (1.0, 1.6), 25.0
    ),
    "bus": VehicleClass("bus", CLS_TRUCK, (12.0, 15.0), (2.5, 2.55), (3.0, 3.4), (1.0, 1.4), 22.0),
}

# per-vehicle driver parameters for the krauss / idm / mixed models (uniform ranges)
DRIVER_RANGES: dict[str, tuple[float, float]] = {
    "decel": (2.5, 7.5),  # m/s^2, comfortable braking
    "tau": (0.6, 1.6),  # s, desired time headway / reaction
    "sigma": (0.0, 0.7),  # Krauss imperfection (IDM ignores it)
    "lcLookaheadLeft": (1.0, 3.0),  # look-ahead factor for changes to the left
    "lcStrategic": (0.3, 2.0),  # eagerness for route-bound changes
    "lcSpeedGain": (0.3, 2.0),  # eagerness for overtaking
    "lcKeepRight": (0.3, 2.0),  # eagerness to return right (> 0: keep-right changes happen)
}

# the ego's vType attributes per style (default: SUMO's passenger car, as before)
EGO_STYLES: dict[str, dict[str, float]] = {
    EgoStyle.CAUTIOUS: {
        "accel": 1.8,
        "decel": 3.5,
        "tau": 1.6,
        "sigma": 0.2,
        "speedFactor": 0.9,
        "jmDriveAfterYellowTime": 0.0,
    },
    EgoStyle.ASSERTIVE: {
        "accel": 3.5,
        "decel": 6.0,
        "tau": 0.6,
        "sigma": 0.5,
        "speedFactor": 1.15,
        # keeps going on a yellow of up to 4 s and on a red that began under 0.5 s ago
        "jmDriveAfterYellowTime": 4.0,
        "jmDriveAfterRedTime": 0.5,
    },
}
EGO_DIMS_M = (4.6, 1.9, 1.5)
SUMO_PASSENGER_DECEL_MPS2 = 4.5  # SUMO's default vType braking (the default ego's)


def ego_decel_mps2(cfg: SimConfig) -> float:
    """The ego's comfortable braking: its style's vType `decel`, else SUMO's default."""
    style = EGO_STYLES.get(EgoStyle(cfg.ego_style), {})
    return float(style.get("decel", SUMO_PASSENGER_DECEL_MPS2))


@dataclass(frozen=True)
class VehicleSpec:
    """One background vehicle's own vType."""

    type_id: str
    vclass: str
    classification: int
    length_m: float
    width_m: float
    height_m: float
    attrs: tuple[tuple[str, str], ...]  # further vType attributes (driver, speeds)


def is_default(cfg: SimConfig) -> bool:
    """Whether the fleet is the old one (two libsumo-defined types, SUMO's drivers)."""
    return (
        cfg.vehicle_mix == "default"
        and cfg.driver_model == DriverModel.DEFAULT
        and cfg.ego_style == EgoStyle.DEFAULT
    )


def draw_fleet(cfg: SimConfig) -> list[VehicleSpec]:
    """One vType per background vehicle `v0000..`, drawn from the fleet's own generator."""
    rng = np.random.default_rng([cfg.seed, 17])
    shares = parse_mix(cfg.vehicle_mix)
    names = list(shares)
    p = np.array([shares[n] for n in names])
    fixed = cfg.vehicle_mix == "default"
    out: list[VehicleSpec] = []
    for k in range(cfg.vehicles):
        vc = VEHICLE_CLASSES[names[int(rng.choice(len(names), p=p))]]
        if fixed:  # the old sizes: cars 4.5x1.8x1.5 m, trucks 8x2.4x3.2 m
            length, width, height = (4.5, 1.8, 1.5) if vc.name == "car" else (8.0, 2.4, 3.2)
        else:
            length, width, height = (float(rng.uniform(*r)) for r in _dims(vc))
        attrs: dict[str, str] = {}
        if vc.max_speed_mps is not None:
            attrs["maxSpeed"] = f"{vc.max_speed_mps:g}"
        if not fixed:
            attrs["accel"] = f"{rng.uniform(*vc.accel_mps2):.2f}"
        if cfg.driver_model != DriverModel.DEFAULT:
            attrs.update(_driver(cfg.driver_model, rng))
        out.append(
            VehicleSpec(
                f"t_v{k:04d}",
                vc.name,
                vc.classification,
                round(length, 2),
                round(width, 2),
                round(height, 2),
                tuple(sorted(attrs.items())),
            )
        )
    return out


def _dims(vc: VehicleClass) -> tuple[tuple[float, float], ...]:
    return (vc.length_m, vc.width_m, vc.height_m)


def _driver(model: str, rng: np.random.Generator) -> dict[str, str]:
    if model == DriverModel.MIXED:
        cf = "IDM" if rng.random() < 0.5 else "Krauss"
    else:
        cf = "IDM" if model == DriverModel.IDM else "Krauss"
    out = {"carFollowModel": cf}
    for key, (lo, hi) in DRIVER_RANGES.items():
        out[key] = f"{rng.uniform(lo, hi):.2f}"
    return out


def write_types(path: Path, cfg: SimConfig, fleet: list[VehicleSpec]) -> Path:
    """The additional file with every background vType and the ego's (SUMO `-a`)."""
    root = ET.Element("additional")
    for spec in fleet:
        el = ET.SubElement(root, "vType", id=spec.type_id)
        el.set("length", f"{spec.length_m:g}")
        el.set("width", f"{spec.width_m:g}")
        el.set("height", f"{spec.height_m:g}")
        for key, value in spec.attrs:
            el.set(key, value)
    ego = ET.SubElement(root, "vType", id="ego")
    ego.set("length", f"{EGO_DIMS_M[0]:g}")
    ego.set("width", f"{EGO_DIMS_M[1]:g}")
    for key, number in EGO_STYLES.get(cfg.ego_style, {}).items():
        ego.set(key, f"{number:g}")
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path


def fleet_summary(fleet: list[VehicleSpec]) -> dict[str, object]:
    """Counts and length ranges per class, for the world record."""
    out: dict[str, object] = {}
    for name in VEHICLE_CLASSES:
        lengths = [s.length_m for s in fleet if s.vclass == name]
        if lengths:
            out[name] = {"count": len(lengths), "length_m": [min(lengths), max(lengths)]}
    return out
