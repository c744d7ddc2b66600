"""Voxel feature encoder (HardVFE-like PointNet): per-point features with cluster-centre and voxel-centre offsets,
stacked Linear-BN-ReLU layers with max pooling over the voxel's points (concatenated back in inner layers)."""

from __future__ import annotations

import torch
from torch import nn

from perception.detection.config import VoxelConfig


class VFELayer(nn.Module):
    def __init__(self, c_in: int, c_out: int, cat_max: bool):
        super().__init__()
        self.linear = nn.Linear(c_in, c_out, bias=False)
        self.norm = nn.BatchNorm1d(c_out, eps=1e-3, momentum=0.01)
        self.cat_max = cat_max

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:  # x (V, M, C), mask (V, M, 1)
        v, m, _ = x.shape
        h = self.linear(x)  # (V, M, C')
        c = h.shape[-1]
        h = torch.relu(self.norm(h.reshape(v * m, c)).reshape(v, m, c)) * mask
        pooled = h.max(dim=1, keepdim=True).values  # (V, 1, C')
        if self.cat_max:
            return torch.cat([h, pooled.expand(-1, m, -1)], dim=2) * mask  # (V, M, 2C')
        return pooled.squeeze(1)  # (V, C')


class HardVFE(nn.Module):
    """(V, M, F) points per voxel -> (V, C) voxel features."""

    def __init__(self, cfg: VoxelConfig, feat_channels: tuple[int, ...] = (16, 16)):
        super().__init__()
        self.cfg = cfg
        c_in = cfg.point_features + 6  # + cluster offset (3) + voxel-centre offset (3)
        layers = []
        for i, c in enumerate(feat_channels):
            last = i == len(feat_channels) - 1
            layers.append(VFELayer(c_in, c, cat_max=not last))
            c_in = 2 * c
        self.layers = nn.ModuleList(layers)
        self.out_channels = feat_channels[-1]

    def forward(self, voxels: torch.Tensor, num_points: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
        # voxels (V, M, F), num_points (V,), coords (V, 4) [b, z, y, x]
        m = voxels.shape[1]
        mask = (torch.arange(m, device=voxels.device)[None] < num_points[:, None]).unsqueeze(2).to(voxels.dtype)
        xyz = voxels[..., :3]
        mean = (xyz * mask).sum(1, keepdim=True) / num_points.clamp(min=1).view(-1, 1, 1).to(voxels.dtype)
        vs = voxels.new_tensor(self.cfg.voxel_size)
        lo = voxels.new_tensor(self.cfg.point_range[:3])
        centre = (coords[:, [3, 2, 1]].to(voxels.dtype) + 0.5) * vs + lo  # (V, 3) x y z
        x = torch.cat([voxels, xyz - mean, xyz - centre[:, None]], dim=2) * mask  # (V, M, F + 6)
        for layer in self.layers:
            x = layer(x, mask)
        return x  # (V, C)
