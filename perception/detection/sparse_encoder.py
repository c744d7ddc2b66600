"""3D sparse-convolution encoder (spconv): SubM input conv, three stages of SparseBasicBlocks with two stride-2
sparse convs (z without padding), SubM output conv. CODa: [36, 560, 560] -> [8, 140, 140] cells."""

from __future__ import annotations

import spconv.pytorch as spconv
import torch
from torch import nn

from perception.detection.config import SparseEncoderConfig
from perception.ops.spconv_patch import apply_spconv_cpu_patch


def _bn(c: int) -> nn.BatchNorm1d:
    return nn.BatchNorm1d(c, eps=1e-3, momentum=0.01)


class SparseBasicBlock(spconv.SparseModule):
    def __init__(self, c: int, key: str):
        super().__init__()
        self.conv1 = spconv.SubMConv3d(c, c, 3, padding=1, bias=False, indice_key=key)
        self.bn1 = _bn(c)
        self.conv2 = spconv.SubMConv3d(c, c, 3, padding=1, bias=False, indice_key=key)
        self.bn2 = _bn(c)

    def forward(self, x: spconv.SparseConvTensor) -> spconv.SparseConvTensor:
        identity = x.features
        out = self.conv1(x)
        out = out.replace_feature(torch.relu(self.bn1(out.features)))
        out = self.conv2(out)
        return out.replace_feature(torch.relu(self.bn2(out.features) + identity))


def _conv_bn_relu(conv: spconv.SparseModule, c: int) -> spconv.SparseSequential:
    return spconv.SparseSequential(conv, _bn(c), nn.ReLU())


class SparseEncoder(nn.Module):
    """(V, C_in) voxel features at coords (V, 4) [b, z, y, x] -> sparse features (V', C_out) on the encoder grid."""

    def __init__(self, c_in: int, grid_size: tuple[int, int, int], cfg: SparseEncoderConfig):
        super().__init__()
        apply_spconv_cpu_patch()
        c0, c1, c2, c3 = cfg.channels
        nx, ny, nz = grid_size
        self.spatial_shape = [nz, ny, nx]
        n = cfg.blocks_per_stage
        self.conv_input = _conv_bn_relu(spconv.SubMConv3d(c_in, c0, 3, padding=1, bias=False, indice_key="subm1"), c0)
        self.stage1 = spconv.SparseSequential(
            *[SparseBasicBlock(c0, "subm1") for _ in range(n)],
            _conv_bn_relu(spconv.SparseConv3d(c0, c1, 3, stride=2, padding=(0, 1, 1), bias=False), c1),
        )
        self.stage2 = spconv.SparseSequential(
            *[SparseBasicBlock(c1, "subm2") for _ in range(n)],
            _conv_bn_relu(spconv.SparseConv3d(c1, c2, 3, stride=2, padding=(0, 1, 1), bias=False), c2),
        )
        self.stage3 = spconv.SparseSequential(*[SparseBasicBlock(c2, "subm3") for _ in range(n)])
        self.conv_out = _conv_bn_relu(spconv.SubMConv3d(c2, c3, 3, padding=1, bias=False, indice_key="subm4"), c3)
        self.out_channels = c3

    def output_shape(self) -> tuple[int, int, int]:
        """(Z, Y, X) after the two stride-2 convs (z unpadded, y and x padded by one)."""
        z, y, x = self.spatial_shape
        for _ in range(2):
            z, y, x = (z - 3) // 2 + 1, (y - 1) // 2 + 1, (x - 1) // 2 + 1
        return z, y, x

    def forward(self, feats: torch.Tensor, coords: torch.Tensor, batch_size: int):
        if len(feats) == 0:  # no point in range: spconv cannot run on an empty set; nothing to encode
            return feats.new_zeros(0, self.out_channels), coords.new_zeros(0, 4), self.output_shape()
        x = spconv.SparseConvTensor(feats, coords.int(), self.spatial_shape, batch_size)
        x = self.conv_out(self.stage3(self.stage2(self.stage1(self.conv_input(x)))))
        return x.features, x.indices.long(), tuple(x.spatial_shape)  # (V', C), (V', 4) b z y x, (Z, Y, X)
