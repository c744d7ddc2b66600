"""Box <-> regression code: ``[x, y, z, l, w, h, yaw]`` (perception.core.boxes) <-> ``[x, y, z, log l, log w, log h,
sin yaw, cos yaw]``, metres."""

from __future__ import annotations

import torch


def encode_boxes(boxes: torch.Tensor) -> torch.Tensor:  # (N, 7) -> (N, 8)
    return torch.cat([boxes[:, :3], boxes[:, 3:6].clamp(min=1e-3).log(), boxes[:, 6:7].sin(), boxes[:, 6:7].cos()], 1)


def decode_boxes(code: torch.Tensor) -> torch.Tensor:  # (..., 8) -> (..., 7)
    yaw = torch.atan2(code[..., 6], code[..., 7])  # [-pi, pi]
    yaw = torch.where(yaw <= -torch.pi, yaw + 2 * torch.pi, yaw)  # (-pi, pi]
    return torch.cat([code[..., :3], code[..., 3:6].exp(), yaw[..., None]], -1)
