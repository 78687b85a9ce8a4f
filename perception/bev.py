"""The bird's-eye model: six surround images in, an evidential class grid out.

`BevModel.predict(images)` takes uint8 BGR images (n, cameras, H, W, 3) in the rig's camera
order and returns, per frame and grid cell, the Dirichlet concentrations of the classes and the
paper's two uncertainties (perception.evidential): aleatoric -max_c p_c and epistemic C / S.
`vehicle_boxes` groups the cells of class vehicle into boxes; `uncertainty_ahead` is the mean
epistemic uncertainty of the cells in front of the ego (its lane, a few metres on).

Grid convention: `cells` x `cells` of `cell_m` metres, row 0 the far edge ahead, column 0 the
far edge on the left, the ego at the centre (as the simulator's /ground_truth/bev).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch import Tensor, nn

from perception.bev_net import BevGeometry, LiftSplatShoot, RigCamera
from perception.config import ModelConfig, Task
from perception.errors import ModelError
from perception.evidential import dirichlet_alpha
from perception.models import WRAPPERS, Model, _fields_of, resize_images

BEV_LABELS = ("other", "drivable_area", "lane_marking", "vehicle")
# the region "directly ahead" of the ego: its lane, from the bumper to this far
AHEAD_FWD_M = (3.0, 30.0)
AHEAD_HALF_WIDTH_M = 1.75


def rig_of(cfg: ModelConfig) -> list[RigCamera]:
    """The rig the network was built for, from the config's `cameras` (yaw degrees, by name)."""
    a = cfg.arch
    try:
        yaws = [float(part.split(":")[1]) for part in str(a["cameras"]).split(",")]
        return [
            RigCamera(
                np.radians(y).item(),
                float(a["f_px"]),
                float(a["cx"]),
                float(a["cy"]),
                float(a["mount_height_m"]),
            )
            for y in yaws
        ]
    except (KeyError, IndexError, ValueError) as err:
        raise ModelError(f"model {cfg.name}: malformed rig in its config ({err})") from err


def camera_names(cfg: ModelConfig) -> list[str]:
    return [part.split(":")[0] for part in str(cfg.arch.get("cameras", "")).split(",") if part]


def geometry_of(cfg: ModelConfig) -> BevGeometry:
    a = cfg.arch
    return BevGeometry(
        image_height=cfg.input_height,
        image_width=cfg.input_width,
        depth_min_m=float(a.get("depth_min_m", 2.0)),
        depth_max_m=float(a.get("depth_max_m", 50.0)),
        depth_bins=int(a.get("depth_bins", 16)),
        cells=int(a.get("cells", 200)),
        cell_m=float(a.get("cell_m", 0.5)),
        stride=int(a.get("stride", 8)),
    )


def build_lss(cfg: ModelConfig) -> nn.Module:
    return LiftSplatShoot(
        rig_of(cfg),
        geometry_of(cfg),
        cfg.n_classes,
        enc_width=int(cfg.arch.get("enc_width", 16)),
        context=int(cfg.arch.get("context", 16)),
        bev_width=int(cfg.arch.get("bev_width", 24)),
    )


@dataclass(frozen=True)
class BevPrediction:
    """Per frame and cell; arrays (n, cells, cells) but alpha and prob (n, K, cells, cells)."""

    alpha: np.ndarray
    prob: np.ndarray
    aleatoric: np.ndarray
    epistemic: np.ndarray
    label: np.ndarray  # uint8 index into label_names
    label_names: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.label)


def fields_of_grid(alpha: np.ndarray) -> dict[str, np.ndarray]:
    """The per-input fields of perception.models, per cell (the class axis is axis 1 too)."""
    values = _fields_of(alpha)
    values["label"] = values["label"].astype(np.uint8)
    return values


class BevModel(Model):
    """Surround BGR uint8 images (n, cameras, h, w, 3) -> an evidential class grid per frame."""

    def __init__(self, net: nn.Module, config: ModelConfig) -> None:
        if "vehicle" not in config.label_names:
            raise ModelError(f"model {config.name}: a bird's-eye model needs a 'vehicle' label")
        super().__init__(net, config)

    @property
    def n_cameras(self) -> int:
        return len(camera_names(self.config))

    @property
    def cells(self) -> int:
        return int(self.config.arch.get("cells", 200))

    @property
    def cell_m(self) -> float:
        return float(self.config.arch.get("cell_m", 0.5))

    def to_tensor(self, inputs: np.ndarray) -> Tensor:
        n_cams = self.n_cameras
        if inputs.ndim != 5 or inputs.shape[1] != n_cams or inputs.shape[4] != 3:
            raise ModelError(
                f"model {self.name}: expected uint8 BGR images (n, {n_cams}, h, w, 3), "
                f"got {inputs.dtype} {inputs.shape}"
            )
        if inputs.dtype != np.uint8:
            raise ModelError(f"model {self.name}: expected uint8 images, got {inputs.dtype}")
        n = len(inputs)
        h, w = self.config.input_height, self.config.input_width
        flat = resize_images(inputs.reshape(-1, *inputs.shape[2:]), h, w)
        x = torch.from_numpy(np.ascontiguousarray(flat)).permute(0, 3, 1, 2).float()
        x = self.normalise(x * (1.0 / 255.0))
        return x.view(n, n_cams, 3, h, w)

    def alpha(self, inputs: np.ndarray, batch: int = 8) -> np.ndarray:
        if batch < 1:
            raise ModelError(f"model {self.name}: batch must be >= 1, got {batch}")
        self.net.eval()
        k, c = self.config.n_classes, self.cells
        out = np.empty((len(inputs), k, c, c), dtype=np.float32)
        with torch.inference_mode():
            for start in range(0, len(inputs), batch):
                sl = slice(start, min(start + batch, len(inputs)))
                # ReLU + 1 is elementwise: the class axis may stay where the network has it
                out[sl] = dirichlet_alpha(self.net(self.to_tensor(inputs[sl]))).numpy()
        return out

    def predict(self, inputs: np.ndarray, batch: int = 8) -> BevPrediction:  # type: ignore[override]
        values = fields_of_grid(self.alpha(inputs, batch))
        return BevPrediction(label_names=self.config.label_names, **values)


WRAPPERS[Task.BEV] = BevModel


def ahead_mask(cells: int, cell_m: float) -> np.ndarray:
    """bool (cells, cells): the cells of the region directly ahead of the ego."""
    half = cells * cell_m / 2.0
    centre = (np.arange(cells) + 0.5) * cell_m
    fwd = half - centre[:, None]
    left = half - centre[None, :]
    lo, hi = AHEAD_FWD_M
    out: np.ndarray = (fwd >= lo) & (fwd <= hi) & (np.abs(left) <= AHEAD_HALF_WIDTH_M)
    return out


def uncertainty_ahead(epistemic: np.ndarray, cell_m: float) -> np.ndarray:
    """float (n,): the mean epistemic uncertainty of the cells ahead, per frame."""
    mask = ahead_mask(epistemic.shape[-1], cell_m)
    out: np.ndarray = epistemic[:, mask].mean(axis=1)
    return out


@dataclass(frozen=True)
class GridBox:
    """A group of vehicle cells, as a box in the ego frame."""

    fwd_m: float
    left_m: float
    yaw_rad: float  # relative to the ego's heading
    length_m: float
    width_m: float
    cells: int


def vehicle_boxes(
    label: np.ndarray, cell_m: float, vehicle: int, min_cells: int = 4
) -> list[GridBox]:
    """The 8-connected groups of `vehicle` cells of one grid (cells, cells), as boxes."""
    mask = (label == vehicle).astype(np.uint8)
    n, comp, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    half = label.shape[0] * cell_m / 2.0
    out = []
    for i in range(1, n):
        if stats[i, cv2.CC_STAT_AREA] < min_cells:
            continue
        rows, cols = np.nonzero(comp == i)
        pts = np.stack([cols, rows], axis=1).astype(np.float32)
        (cc, rr), (w, h), angle = cv2.minAreaRect(pts)
        w, h = (w + 1.0) * cell_m, (h + 1.0) * cell_m
        # minAreaRect's angle is in image axes (x right = -left, y down = -fwd)
        theta = np.radians(angle)
        along_x = w >= h
        length, width = (w, h) if along_x else (h, w)
        dir_img = (np.cos(theta), np.sin(theta)) if along_x else (-np.sin(theta), np.cos(theta))
        yaw = float(np.arctan2(-dir_img[0], -dir_img[1]))  # (left, fwd) components
        yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2  # a box has no front: fold into -90..90
        out.append(
            GridBox(
                fwd_m=float(half - (rr + 0.5) * cell_m),
                left_m=float(half - (cc + 0.5) * cell_m),
                yaw_rad=yaw,
                length_m=float(length),
                width_m=float(width),
                cells=int(stats[i, cv2.CC_STAT_AREA]),
            )
        )
    return out
