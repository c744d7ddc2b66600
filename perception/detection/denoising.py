"""Denoising queries (DN-DETR / CMT style): noisy copies of the ground-truth centres as extra reference points.

Per group, every ground-truth centre is moved by U(-1, 1) * size / 2 * noise; when the norm of the unit noise exceeds
``split`` the query must predict background. Groups do not see each other, the matching queries do not see any
denoising query, and padding slots (samples with fewer boxes) are seen by no other query.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class DenoisingQueries:
    ref: torch.Tensor  # (B, G * P, 3) normalised reference points
    labels: torch.Tensor  # (B, G * P) class, num_classes = background, -1 = padding
    target_code: torch.Tensor  # (B, G * P, 8)
    attn_mask: torch.Tensor  # (B, T, T) bool, True = blocked, T = G * P + num_queries

    @property
    def count(self) -> int:
        return self.ref.shape[1]


def make_denoising_queries(
    gt_boxes: list[torch.Tensor],  # per sample (G_b, 7)
    gt_labels: list[torch.Tensor],  # per sample (G_b,)
    gt_code: list[torch.Tensor],  # per sample (G_b, 8)
    groups: int,
    noise: float,
    split: float,
    num_queries: int,
    num_classes: int,
    point_range: tuple[float, ...],
    generator: torch.Generator | None,
) -> DenoisingQueries | None:
    b = len(gt_boxes)
    p = max((len(g) for g in gt_boxes), default=0)
    if groups <= 0 or p == 0:
        return None
    dev = gt_boxes[0].device
    lo = torch.tensor(point_range[:3], device=dev)
    size = torch.tensor(point_range[3:], device=dev) - lo
    n = groups * p
    ref = torch.rand(b, n, 3, generator=generator, device=dev)
    labels = torch.full((b, n), -1, dtype=torch.long, device=dev)
    code = torch.zeros(b, n, 8, device=dev)
    for i in range(b):
        g = len(gt_boxes[i])
        if g == 0:
            continue
        u = torch.rand(groups, g, 3, generator=generator, device=dev) * 2 - 1  # (G, g, 3)
        centre = gt_boxes[i][None, :, :3] + u * gt_boxes[i][None, :, 3:6] / 2 * noise
        slots = (torch.arange(groups, device=dev)[:, None] * p + torch.arange(g, device=dev)[None]).reshape(-1)
        ref[i, slots] = ((centre - lo) / size).clamp(0, 1).reshape(-1, 3)
        lab = gt_labels[i][None].expand(groups, -1).clone()
        lab[u.norm(dim=-1) > split] = num_classes
        labels[i, slots] = lab.reshape(-1)
        code[i, slots] = gt_code[i][None].expand(groups, -1, -1).reshape(-1, 8)
    t = n + num_queries
    group_of = torch.arange(n, device=dev) // p
    mask = torch.ones(t, t, dtype=torch.bool, device=dev)
    mask[:n, :n] = group_of[:, None] != group_of[None, :]  # denoising groups see only themselves
    mask[:n, n:] = False  # ... and the matching queries
    mask[n:, n:] = False  # matching queries see each other, never the denoising part
    mask = mask[None].repeat(b, 1, 1)
    pad = labels == -1  # (B, n)
    mask[:, :, :n] |= pad[:, None, :]
    idx = torch.arange(n, device=dev)
    mask[:, idx, idx] = False  # every query sees itself (no empty attention row)
    return DenoisingQueries(ref, labels, code, mask)
