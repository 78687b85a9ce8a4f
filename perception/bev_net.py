"""A compact Lift-Splat-Shoot (Philion and Fidler 2020) for a fixed surround rig, on the CPU.

Lift: a small image encoder gives, per feature pixel of every camera, a context vector and a
distribution over `depth_bins` depths; their outer product places the context along the pixel's
ray, weighted by how likely each depth is. Splat: every (camera, depth, pixel) point of that
frustum falls into one cell of the bird's-eye grid (the rig's intrinsics and extrinsics, fixed
for the network, give the cell once, at construction); the points of a cell are summed
(sum pooling). Shoot: a small bird's-eye decoder turns the pooled grid into per-cell logits,
which an evidential head reads as Dirichlet evidence (ReLU, perception.evidential).

The rig is a list of (yaw, pinhole intrinsics, mount height) with no pitch or roll, as the
simulator's (`audit.sim.surround`); cameras sit above the ego's centre.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from perception.nets import conv_bn_relu

STRIDES = (4, 8)  # image pixels per encoder feature pixel, as the encoder allows


@dataclass(frozen=True)
class RigCamera:
    yaw_rad: float  # counter-clockwise from the ego's heading
    f_px: float
    cx: float
    cy: float
    height_m: float  # above the ground


@dataclass(frozen=True)
class BevGeometry:
    image_height: int
    image_width: int
    depth_min_m: float
    depth_max_m: float
    depth_bins: int
    cells: int  # output grid side (cells x cells)
    cell_m: float  # output cell size; the splat grid has cells twice that size
    z_min_m: float = -1.0
    z_max_m: float = 4.0
    stride: int = 4

    @property
    def splat_cells(self) -> int:
        return self.cells // 2

    def depths(self) -> Tensor:
        return torch.linspace(self.depth_min_m, self.depth_max_m, self.depth_bins)


def frustum_cells(rig: Sequence[RigCamera], geo: BevGeometry) -> tuple[Tensor, Tensor]:
    """(cell index, valid) of every frustum point, shape (N, D, h, w), on the splat grid.

    Grid convention (as the ground truth): row 0 the far edge ahead, column 0 the far edge
    on the left, the ego at the centre."""
    h, w = geo.image_height // geo.stride, geo.image_width // geo.stride
    v = (torch.arange(h, dtype=torch.float64) + 0.5) * geo.stride
    u = (torch.arange(w, dtype=torch.float64) + 0.5) * geo.stride
    d = geo.depths().double()
    dd, vv, uu = torch.meshgrid(d, v, u, indexing="ij")
    half = geo.splat_cells * geo.cell_m  # splat cells are 2 * cell_m: half side in metres
    size = 2.0 * geo.cell_m
    idx, ok = [], []
    for cam in rig:
        side = -(uu - cam.cx) * dd / cam.f_px
        up = cam.height_m - (vv - cam.cy) * dd / cam.f_px
        c, s = math.cos(cam.yaw_rad), math.sin(cam.yaw_rad)
        fwd, left = c * dd - s * side, s * dd + c * side
        row = torch.floor((half - fwd) / size).long()
        col = torch.floor((half - left) / size).long()
        n = geo.splat_cells
        valid = (row >= 0) & (row < n) & (col >= 0) & (col < n)
        valid &= (up >= geo.z_min_m) & (up <= geo.z_max_m)
        idx.append(torch.where(valid, row * n + col, 0))
        ok.append(valid)
    return torch.stack(idx), torch.stack(ok)


class ImageEncoder(nn.Module):
    """Stride-4 or -8 conv stack; a 1x1 head gives depth logits and context features."""

    def __init__(self, width: int, depth_bins: int, context: int, stride: int = 4) -> None:
        super().__init__()
        w = width
        self.body = nn.Sequential(
            conv_bn_relu(3, w, stride=2),
            conv_bn_relu(w, 2 * w, stride=2),
            conv_bn_relu(2 * w, 2 * w),
            conv_bn_relu(2 * w, 4 * w, stride=2 if stride == 8 else 1),
            conv_bn_relu(4 * w, 4 * w),
        )
        self.head = nn.Conv2d(4 * w, depth_bins + context, 1)
        self.depth_bins = depth_bins

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        out = self.head(self.body(x))
        depth = out[:, : self.depth_bins].softmax(dim=1)
        return depth, out[:, self.depth_bins :]


class BevDecoder(nn.Module):
    """Splat grid (C, n, n) -> logits (K, 2n, 2n): a down-up pair with a skip at the splat
    resolution, the logits upsampled (bilinear) to the output cells: convolutions at the
    output resolution cost four times as much for edges the truth draws at that size anyway."""

    def __init__(self, context: int, width: int, n_classes: int) -> None:
        super().__init__()
        w = width
        self.stem = conv_bn_relu(context, w)
        self.down = nn.Sequential(conv_bn_relu(w, 2 * w, stride=2), conv_bn_relu(2 * w, 2 * w))
        self.up = nn.Upsample(scale_factor=2.0, mode="bilinear")
        self.fuse = conv_bn_relu(3 * w, w, kernel=1)
        self.head = nn.Conv2d(w, n_classes, 3, padding=1)
        # evidence starts positive (nets.evidence_head): a class whose logits start negative
        # everywhere gets no gradient through the ReLU
        if self.head.bias is not None:
            nn.init.constant_(self.head.bias, 1.0)
        self.out = nn.Upsample(scale_factor=2.0, mode="bilinear")

    def forward(self, x: Tensor) -> Tensor:
        a = self.stem(x)
        b = self.up(self.down(a))
        out: Tensor = self.out(self.head(self.fuse(torch.cat([a, b], dim=1))))
        return out


class LiftSplatShoot(nn.Module):
    """Images (B, N, 3, H, W), normalised -> per-cell logits (B, K, cells, cells)."""

    cell_index: Tensor  # buffers: the splat cell of every frustum point, and whether it has one
    cell_valid: Tensor

    def __init__(
        self,
        rig: Sequence[RigCamera],
        geo: BevGeometry,
        n_classes: int,
        *,
        enc_width: int = 16,
        context: int = 16,
        bev_width: int = 24,
    ) -> None:
        super().__init__()
        if geo.stride not in STRIDES:
            raise ValueError(f"stride must be one of {STRIDES}, got {geo.stride}")
        if geo.image_height % geo.stride or geo.image_width % geo.stride or geo.cells % 4:
            raise ValueError(
                f"image sides must be multiples of the stride {geo.stride} and the grid of 4, "
                f"got {geo.image_width}x{geo.image_height}, {geo.cells} cells"
            )
        self.geo = geo
        self.n_cams = len(rig)
        self.context = context
        self.encoder = ImageEncoder(enc_width, geo.depth_bins, context, geo.stride)
        self.decoder = BevDecoder(context, bev_width, n_classes)
        idx, ok = frustum_cells(rig, geo)
        self.register_buffer("cell_index", idx.flatten(), persistent=False)
        self.register_buffer("cell_valid", ok.flatten().float(), persistent=False)

    def splat(self, x: Tensor) -> Tensor:
        """(B, N, 3, H, W) -> sum-pooled frustum features (B, C, n, n)."""
        b, n = x.shape[:2]
        depth, ctx = self.encoder(x.flatten(0, 1))  # (BN, D, h, w), (BN, C, h, w)
        _, dbins, h, w = depth.shape
        depth = depth.view(b, n, dbins, h, w) * self.cell_valid.view(1, n, dbins, h, w)
        ctx = ctx.view(b, n, 1, self.context, h, w)
        lifted = (depth.unsqueeze(3) * ctx).permute(0, 1, 2, 4, 5, 3)  # (B, N, D, h, w, C)
        lifted = lifted.reshape(b, -1, self.context)
        cells = self.geo.splat_cells
        grid = lifted.new_zeros(b, cells * cells, self.context)
        index = self.cell_index.view(1, -1, 1).expand(b, -1, self.context)
        grid.scatter_add_(1, index, lifted)
        out: Tensor = grid.view(b, cells, cells, self.context).permute(0, 3, 1, 2)
        return out

    def forward(self, x: Tensor) -> Tensor:
        out: Tensor = self.decoder(self.splat(x))
        return out
