"""Image encoder: normalisation, ConvNeXtV2 backbone (depthwise 7x7, LayerNorm, MLP with GRN) and a top-down FPN on
strides 8 / 16 / 32. Weights are trained here (no download)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from perception.detection.config import ImageConfig


class LayerNorm2d(nn.Module):
    """LayerNorm over the channels of a (B, C, H, W) map."""

    def __init__(self, c: int, eps: float = 1e-6):
        super().__init__()
        self.norm = nn.LayerNorm(c, eps=eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


class GRN(nn.Module):
    """Global response normalisation (ConvNeXt V2), channels last."""

    def __init__(self, c: int):
        super().__init__()
        self.gamma = nn.Parameter(torch.zeros(1, 1, 1, c))
        self.beta = nn.Parameter(torch.zeros(1, 1, 1, c))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, H, W, C)
        gx = torch.norm(x, p=2, dim=(1, 2), keepdim=True)
        nx = gx / (gx.mean(dim=-1, keepdim=True) + 1e-6)
        return self.gamma * (x * nx) + self.beta + x


class DropPath(nn.Module):
    """Stochastic depth: drops the residual branch per sample while training."""

    def __init__(self, p: float):
        super().__init__()
        self.p = p

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        keep = 1.0 - self.p
        mask = x.new_empty((x.shape[0],) + (1,) * (x.ndim - 1)).bernoulli_(keep)
        return x * mask / keep


class ConvNeXtV2Block(nn.Module):
    def __init__(self, c: int, drop_path: float):
        super().__init__()
        self.dwconv = nn.Conv2d(c, c, 7, padding=3, groups=c)
        self.norm = nn.LayerNorm(c, eps=1e-6)
        self.pw1 = nn.Linear(c, 4 * c)
        self.grn = GRN(4 * c)
        self.pw2 = nn.Linear(4 * c, c)
        self.drop_path = DropPath(drop_path)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, C, H, W)
        h = self.dwconv(x).permute(0, 2, 3, 1)  # (B, H, W, C)
        h = self.pw2(self.grn(F.gelu(self.pw1(self.norm(h)))))
        return x + self.drop_path(h.permute(0, 3, 1, 2))


class ConvNeXtV2(nn.Module):
    """Returns the stage outputs at strides 8, 16, 32."""

    def __init__(self, depths: tuple[int, ...], dims: tuple[int, ...], drop_path: float):
        super().__init__()
        self.downsample = nn.ModuleList(
            [nn.Sequential(nn.Conv2d(3, dims[0], 4, stride=4), LayerNorm2d(dims[0]))]
            + [nn.Sequential(LayerNorm2d(dims[i]), nn.Conv2d(dims[i], dims[i + 1], 2, stride=2)) for i in range(3)]
        )
        rates = torch.linspace(0, drop_path, sum(depths)).tolist()
        stages, k = [], 0
        for d, c in zip(depths, dims, strict=True):
            stages.append(nn.Sequential(*[ConvNeXtV2Block(c, rates[k + j]) for j in range(d)]))
            k += d
        self.stages = nn.ModuleList(stages)
        self.out_dims = tuple(dims[1:])

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        outs = []
        for i in range(4):
            x = self.stages[i](self.downsample[i](x))
            if i > 0:
                outs.append(x)
        return outs  # strides 8, 16, 32


class FPN(nn.Module):
    """Top-down FPN: 1x1 laterals, nearest upsampling and addition, 3x3 output convs; all levels ``c`` channels."""

    def __init__(self, in_dims: tuple[int, ...], c: int):
        super().__init__()
        self.lateral = nn.ModuleList([nn.Conv2d(d, c, 1) for d in in_dims])
        self.output = nn.ModuleList([nn.Conv2d(c, c, 3, padding=1) for _ in in_dims])

    def forward(self, feats: list[torch.Tensor]) -> list[torch.Tensor]:
        lat = [conv(f) for conv, f in zip(self.lateral, feats, strict=True)]
        for i in range(len(lat) - 1, 0, -1):
            lat[i - 1] = lat[i - 1] + F.interpolate(lat[i], size=lat[i - 1].shape[-2:], mode="nearest")
        return [conv(f) for conv, f in zip(self.output, lat, strict=True)]


class ImageEncoder(nn.Module):
    """(B, J, H, W, 3) uint8 RGB -> three maps (B*J, C, H/s, W/s) for s = 8, 16, 32."""

    def __init__(self, cfg: ImageConfig):
        super().__init__()
        self.backbone = ConvNeXtV2(cfg.depths, cfg.dims, cfg.drop_path)
        self.fpn = FPN(self.backbone.out_dims, cfg.fpn_channels)
        self.register_buffer("mean", torch.tensor(cfg.mean_bgr).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(cfg.std_bgr).view(1, 3, 1, 1), persistent=False)

    def normalise(self, images: torch.Tensor) -> torch.Tensor:
        """(B, J, H, W, 3) uint8 RGB -> (B*J, 3, H, W) float, BGR, (x - mean) / std."""
        x = images.flatten(0, 1).permute(0, 3, 1, 2).flip(1).to(self.mean.dtype)
        return (x - self.mean) / self.std

    def forward(self, images: torch.Tensor) -> list[torch.Tensor]:
        return self.fpn(self.backbone(self.normalise(images)))
