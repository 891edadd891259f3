"""Encoders of the dense (BEV) and sparse (objects, map) branches, the ego status and the command."""

from __future__ import annotations

from abc import ABC, abstractmethod

import torch
from torch import nn

from hybridplan.model.config import FeatureConfig, NetworkConfig
from hybridplan.model.features import EGO_DIM, NO_LIGHT, NUM_POLYLINE_TYPES, OBJECT_DIM, RASTER_CHANNELS


def mlp(dims: list[int], last_act: bool = False, zero_last: bool = False) -> nn.Sequential:
    """Linear layers with ReLU between them; `zero_last` initialises the last layer to output 0."""
    layers: list[nn.Module] = []
    for i in range(len(dims) - 1):
        layers.append(nn.Linear(dims[i], dims[i + 1]))
        if i < len(dims) - 2 or last_act:
            layers.append(nn.ReLU(inplace=True))
    if zero_last:
        nn.init.zeros_(layers[-1 if not last_act else -2].weight)
        nn.init.zeros_(layers[-1 if not last_act else -2].bias)
    return nn.Sequential(*layers)


class BEVEncoder(nn.Module, ABC):
    """Batch → BEV feature map (B, d_model, H', W') covering the raster area of `RasterConfig`.

    Cell (row, col) of the map covers the same ego-frame area as the raster: columns run with
    +x (forward), rows with -y. A camera or LiDAR encoder replaces the raster one by producing a
    map on the same grid from its own batch keys.
    """

    @abstractmethod
    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        ...


class RasterBEVEncoder(BEVEncoder):
    """Small CNN over the uint8 BEV raster: a 4 × 4 patch stem (stride 4), a 3 × 3 layer, a strided
    3 × 3 layer (stride 8 in all: 128 px → 16 × 16 cells) and one more 3 × 3 layer. The stem keeps
    the cost low: no full-resolution activations are stored for the backward pass."""

    def __init__(self, net: NetworkConfig, features: FeatureConfig):
        super().__init__()
        c1, c2, c3 = net.bev_channels
        cin = len(RASTER_CHANNELS)

        def block(a, b, k, stride, pad):
            return [nn.Conv2d(a, b, k, stride, pad, bias=False), nn.BatchNorm2d(b), nn.ReLU(inplace=True)]

        self.net = nn.Sequential(*block(cin, c1, 4, 4, 0), *block(c1, c2, 3, 1, 1), *block(c2, c3, 3, 2, 1),
                                 *block(c3, c3, 3, 1, 1), nn.Conv2d(c3, net.d_model, 1))

    def forward(self, batch):
        return self.net(batch["raster"].to(torch.float32, copy=True).mul_(1.0 / 255.0))  # one 128² copy, not two


class ObjectEncoder(nn.Module):
    """Per-object MLP over box pose, size, heading (cos, sin), velocity and type one-hot."""

    def __init__(self, d: int):
        super().__init__()
        self.net = mlp([OBJECT_DIM, d, d, d])

    def forward(self, objects: torch.Tensor) -> torch.Tensor:
        return self.net(objects)


class MapEncoder(nn.Module):
    """PointNet-style polyline encoder: per-point MLP on (x, y, dx, dy), max-pool, + embeddings of
    the polyline type and of the t0 state of the light governing its lane (or none)."""

    def __init__(self, d: int):
        super().__init__()
        self.point = mlp([4, d, d], last_act=True)
        self.kind = nn.Embedding(NUM_POLYLINE_TYPES, d)
        self.light = nn.Embedding(NO_LIGHT + 1, d)
        self.out = mlp([2 * d, d, d])

    def forward(self, points: torch.Tensor, kinds: torch.Tensor, lights: torch.Tensor) -> torch.Tensor:
        d = torch.diff(points, dim=-2, prepend=points[..., :1, :])
        f = self.point(torch.cat([points, d * 10.0], dim=-1)).amax(dim=-2)
        return self.out(torch.cat([f, self.kind(kinds) + self.light(lights)], dim=-1))


class EgoEncoder(nn.Module):
    def __init__(self, d: int):
        super().__init__()
        self.net = mlp([EGO_DIM, d, d])

    def forward(self, ego: torch.Tensor) -> torch.Tensor:
        return self.net(ego)


class CommandEncoder(nn.Module):
    """The 4-way command (LEFT, STRAIGHT, RIGHT, UNKNOWN) as a learned embedding."""

    def __init__(self, d: int):
        super().__init__()
        self.embed = nn.Embedding(4, d)

    def forward(self, command: torch.Tensor) -> torch.Tensor:
        return self.embed(command)
