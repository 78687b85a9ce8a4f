"""The small networks, written out (no torchvision): a light classifier and a compact ResNeXt."""

from __future__ import annotations

import torch
from torch import Tensor, nn


def conv_bn_relu(
    in_ch: int, out_ch: int, *, stride: int = 1, kernel: int = 3, groups: int = 1
) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(
            in_ch, out_ch, kernel, stride=stride, padding=kernel // 2, groups=groups, bias=False
        ),
        nn.BatchNorm2d(out_ch),
        nn.ReLU(inplace=True),
    )


def evidence_head(in_features: int, n_classes: int) -> nn.Linear:
    """Final layer whose outputs start positive: evidence is ReLU(logits), and a class whose
    logits start negative everywhere gets no gradient through the ReLU and never learns."""
    head = nn.Linear(in_features, n_classes)
    nn.init.constant_(head.bias, 1.0)
    return head


class LightNet(nn.Module):
    """A plain conv stack with max- and mean-pooled features.

    Global max pooling keeps a small bright lamp from being averaged away by the rest of the
    frame; the mean pool carries the global illumination the max alone cannot see.
    """

    def __init__(self, in_channels: int, n_classes: int, width: int = 16) -> None:
        super().__init__()
        w = width
        self.features = nn.Sequential(
            conv_bn_relu(in_channels, w, stride=2),
            conv_bn_relu(w, 2 * w, stride=2),
            conv_bn_relu(2 * w, 2 * w),
            conv_bn_relu(2 * w, 4 * w, stride=2),
            conv_bn_relu(4 * w, 4 * w),
        )
        self.head = evidence_head(8 * w, n_classes)

    def embed(self, x: Tensor) -> Tensor:
        """The pooled features (n, 8 * width) the head reads (and the feature density)."""
        f = self.features(x)
        return torch.cat([f.amax(dim=(2, 3)), f.mean(dim=(2, 3))], dim=1)

    def forward(self, x: Tensor) -> Tensor:
        out: Tensor = self.head(self.embed(x))
        return out


class ResNeXtBlock(nn.Module):
    """Bottleneck with a grouped 3x3 conv (Xie et al. 2017); projection when shapes differ."""

    def __init__(
        self, in_ch: int, out_ch: int, *, stride: int, cardinality: int, bottleneck: int
    ) -> None:
        super().__init__()
        self.body = nn.Sequential(
            conv_bn_relu(in_ch, bottleneck, kernel=1),
            conv_bn_relu(bottleneck, bottleneck, stride=stride, groups=cardinality),
            nn.Conv2d(bottleneck, out_ch, 1, bias=False),
            nn.BatchNorm2d(out_ch),
        )
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or in_ch != out_ch:
            self.shortcut = nn.Sequential(
                nn.Conv2d(in_ch, out_ch, 1, stride=stride, bias=False), nn.BatchNorm2d(out_ch)
            )
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: Tensor) -> Tensor:
        out: Tensor = self.act(self.body(x) + self.shortcut(x))
        return out


class CompactResNeXt(nn.Module):
    """Stem, then stages of ResNeXt blocks that halve the resolution and double the width."""

    def __init__(
        self,
        in_channels: int,
        n_classes: int,
        *,
        stem_width: int = 32,
        stages: int = 3,
        blocks_per_stage: int = 1,
        cardinality: int = 8,
    ) -> None:
        super().__init__()
        # stride-2 stem: full-resolution layers dominate the cost on a CPU
        layers: list[nn.Module] = [conv_bn_relu(in_channels, stem_width, stride=2)]
        ch = stem_width
        for _ in range(stages):
            out_ch = 2 * ch
            for b in range(blocks_per_stage):
                layers.append(
                    ResNeXtBlock(
                        ch if b == 0 else out_ch,
                        out_ch,
                        stride=2 if b == 0 else 1,
                        cardinality=cardinality,
                        bottleneck=ch,
                    )
                )
            ch = out_ch
        self.features = nn.Sequential(*layers)
        self.head = evidence_head(ch, n_classes)

    def forward(self, x: Tensor) -> Tensor:
        out: Tensor = self.head(self.features(x).mean(dim=(2, 3)))
        return out
