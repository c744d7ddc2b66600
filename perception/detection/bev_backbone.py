"""Sparse tokens -> dense BEV map, SECOND backbone and SECONDFPN neck."""

from __future__ import annotations

import torch
from torch import nn

from perception.detection.config import BEVConfig


def tokens_to_bev(
    feats: torch.Tensor,  # (N, C)
    coords: torch.Tensor,  # (N, 4) [b, z, y, x] on the encoder grid
    batch_size: int,
    grid: tuple[int, int, int],  # (nx, ny, nz) encoder grid
    z_cells: int,
) -> torch.Tensor:  # (B, C * z_cells, ny, nx)
    """Scatter-add tokens into a dense grid whose z is pooled to ``z_cells`` cells (duplicates add up)."""
    nx, ny, nz = grid
    c = feats.shape[1]
    zc = coords[:, 1] * z_cells // nz
    flat = ((coords[:, 0] * z_cells + zc) * ny + coords[:, 2]) * nx + coords[:, 3]
    dense = feats.new_zeros(batch_size * z_cells * ny * nx, c)
    dense = dense.index_add(0, flat, feats)
    dense = dense.view(batch_size, z_cells, ny, nx, c).permute(0, 4, 1, 2, 3)  # (B, C, Z, Y, X)
    return dense.reshape(batch_size, c * z_cells, ny, nx)


def _cbr(c_in: int, c_out: int, stride: int = 1) -> list[nn.Module]:
    return [nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False), nn.BatchNorm2d(c_out, eps=1e-3, momentum=0.01), nn.ReLU()]


class SECOND(nn.Module):
    def __init__(self, c_in: int, cfg: BEVConfig):
        super().__init__()
        blocks = []
        for c, n, s in zip(cfg.second_channels, cfg.second_layers, cfg.second_strides, strict=True):
            layers = _cbr(c_in, c, s)
            for _ in range(n):
                layers += _cbr(c, c)
            blocks.append(nn.Sequential(*layers))
            c_in = c
        self.blocks = nn.ModuleList(blocks)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        outs = []
        for block in self.blocks:
            x = block(x)
            outs.append(x)
        return outs


class SECONDFPN(nn.Module):
    """Brings every SECOND level to the stride of level 0 / upsample[0] and concatenates them."""

    def __init__(self, cfg: BEVConfig):
        super().__init__()
        deblocks = []
        for c_in, c_out, up in zip(cfg.second_channels, cfg.fpn_channels, cfg.fpn_upsample, strict=True):
            if up >= 1:
                s = int(round(up))
                conv = nn.ConvTranspose2d(c_in, c_out, s, stride=s, bias=False)
            else:
                s = int(round(1 / up))
                conv = nn.Conv2d(c_in, c_out, s, stride=s, bias=False)
            deblocks.append(nn.Sequential(conv, nn.BatchNorm2d(c_out, eps=1e-3, momentum=0.01), nn.ReLU()))
        self.deblocks = nn.ModuleList(deblocks)

    def forward(self, feats: list[torch.Tensor]) -> torch.Tensor:
        return torch.cat([d(f) for d, f in zip(self.deblocks, feats, strict=True)], dim=1)


class BEVBackbone(nn.Module):
    """(B, C*Z, Y, X) -> (B, sum(fpn_channels), Y / stride, X / stride)."""

    def __init__(self, c_in: int, cfg: BEVConfig):
        super().__init__()
        self.backbone = SECOND(c_in, cfg)
        self.neck = SECONDFPN(cfg)
        self.out_channels = cfg.out_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.neck(self.backbone(x))
