"""Bidirectional Mamba (LION variant) and the post-norm residual layer used by the MM-Blocks.

BiMamba: ``in_proj`` and ``out_proj`` are shared by both directions; the backward direction has its own depthwise
conv1d, ``x_proj``, ``dt_proj``, ``A`` and ``D``; the two outputs are summed before ``out_proj``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

from perception.detection.image_encoder import DropPath
from perception.ops.selective_scan import selective_scan


def causal_depthwise_conv1d(
    x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, reverse: bool = False
) -> torch.Tensor:
    """x (K, D, L), weight (D, 1, W), bias (D,) -> (K, D, L): ``F.conv1d(x, weight, bias, padding=W - 1,
    groups=D)[..., :L]`` as W shifted multiply-adds (oneDNN's depthwise conv1d is slow on small CPU inputs).

    ``reverse``: the same convolution applied to the reversed sequence, read back in the original order
    (``y[t] = b + sum_k w[k] x[t + W - 1 - k]``), so the backward direction needs no flips.
    """
    w = weight.shape[-1]
    length = x.shape[-1]
    xp = F.pad(x, (0, w - 1) if reverse else (w - 1, 0))
    y = bias[None, :, None]
    for k in range(w):
        start = w - 1 - k if reverse else k
        y = y + xp[..., start : start + length] * weight[None, :, 0, k, None]
    return y


class SSMDirection(nn.Module):
    """One scan direction: causal depthwise conv1d, input-dependent (dt, B, C), selective scan, D skip, z gate."""

    def __init__(self, d_inner: int, d_state: int, d_conv: int, dt_rank: int, dt_min=1e-3, dt_max=0.1):
        super().__init__()
        self.d_state, self.dt_rank = d_state, dt_rank
        self.conv1d = nn.Conv1d(d_inner, d_inner, d_conv, groups=d_inner, padding=d_conv - 1)
        self.x_proj = nn.Linear(d_inner, dt_rank + 2 * d_state, bias=False)
        self.dt_proj = nn.Linear(dt_rank, d_inner, bias=True)
        nn.init.uniform_(self.dt_proj.weight, -(dt_rank**-0.5), dt_rank**-0.5)
        dt = torch.exp(torch.rand(d_inner) * (math.log(dt_max) - math.log(dt_min)) + math.log(dt_min)).clamp(min=1e-4)
        with torch.no_grad():
            self.dt_proj.bias.copy_(dt + torch.log(-torch.expm1(-dt)))  # inverse softplus
        a = torch.arange(1, d_state + 1, dtype=torch.float32).repeat(d_inner, 1)  # (D, N) S4D-real init
        self.A_log = nn.Parameter(torch.log(a))
        self.D = nn.Parameter(torch.ones(d_inner))

    def forward(self, x: torch.Tensor, z: torch.Tensor, scan: Callable, reverse: bool = False) -> torch.Tensor:
        # x, z (K, D, L); reverse: process the sequence from its end (the backward direction), without flipping
        x = F.silu(causal_depthwise_conv1d(x, self.conv1d.weight, self.conv1d.bias, reverse))
        dbc = self.x_proj(x.transpose(1, 2))  # (K, L, R + 2N)
        dt, b, c = torch.split(dbc, [self.dt_rank, self.d_state, self.d_state], dim=-1)
        dt = (dt @ self.dt_proj.weight.T).transpose(1, 2)  # (K, D, L)
        a = -torch.exp(self.A_log.float())  # (D, N)
        bt, ct = b.transpose(1, 2), c.transpose(1, 2)  # (K, N, L)
        return scan(x, dt, a, bt, ct, self.D.float(), z, self.dt_proj.bias.float(), True, reverse)


class BiMamba(nn.Module):
    """(K, L, C) -> (K, L, C): forward and reversed scans over each group."""

    def __init__(
        self, d_model: int, d_state: int, d_conv: int, expand: int, dt_rank: int, scan: Callable = selective_scan
    ):
        super().__init__()
        d_inner = expand * d_model
        self.in_proj = nn.Linear(d_model, 2 * d_inner, bias=False)
        self.forward_ssm = SSMDirection(d_inner, d_state, d_conv, dt_rank)
        self.backward_ssm = SSMDirection(d_inner, d_state, d_conv, dt_rank)
        self.out_proj = nn.Linear(d_inner, d_model, bias=False)
        self.scan = scan

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        xz = self.in_proj(x).transpose(1, 2)  # (K, 2D, L)
        xi, z = xz.chunk(2, dim=1)
        y = self.forward_ssm(xi, z, self.scan)
        y = y + self.backward_ssm(xi, z, self.scan, reverse=True)  # = flip(ssm_b(flip(x), flip(z)))
        return self.out_proj(y.transpose(1, 2))  # (K, L, C)


class MambaLayer(nn.Module):
    """Post-norm residual: x + DropPath(LayerNorm(BiMamba(x)))."""

    def __init__(self, d_model: int, d_state: int, d_conv: int, expand: int, dt_rank: int, drop_path: float):
        super().__init__()
        self.mixer = BiMamba(d_model, d_state, d_conv, expand, dt_rank)
        self.norm = nn.LayerNorm(d_model)
        self.drop_path = DropPath(drop_path)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (K, L, C)
        return x + self.drop_path(self.norm(self.mixer(x)))
