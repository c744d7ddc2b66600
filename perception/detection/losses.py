"""Sigmoid focal loss and weighted L1 over the decoder layers' outputs (matched and denoising queries)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from perception.detection.config import LossConfig


def sigmoid_focal_loss(logits: torch.Tensor, targets: torch.Tensor, alpha: float, gamma: float) -> torch.Tensor:
    """Element-wise focal loss; logits and one-hot targets (..., C). Returns the sum."""
    p = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    p_t = p * targets + (1 - p) * (1 - targets)
    loss = ce * (1 - p_t).pow(gamma)
    a_t = alpha * targets + (1 - alpha) * (1 - targets)
    return (a_t * loss).sum()


def detection_losses(
    logits: torch.Tensor,  # (T, C) queries of one layer, all samples concatenated
    boxes: torch.Tensor,  # (T, 8)
    labels: torch.Tensor,  # (T,) class index or C for background; -1 ignored
    target_code: torch.Tensor,  # (T, 8) valid where 0 <= label < C
    num_pos: float,  # normaliser (number of ground-truth boxes, >= 1)
    cfg: LossConfig,
) -> tuple[torch.Tensor, torch.Tensor]:
    c = logits.shape[1]
    keep = labels >= 0
    onehot = F.one_hot(labels[keep].clamp(min=0), c + 1)[:, :c].to(logits.dtype)
    cls = cfg.cls_weight * sigmoid_focal_loss(logits[keep], onehot, cfg.focal_alpha, cfg.focal_gamma) / num_pos
    pos = keep & (labels < c)
    w = boxes.new_tensor(cfg.code_weights)
    err = (boxes[pos] - target_code[pos]).abs() * w  # (P, 8)
    if cfg.heading_half_turn:  # the heading against the target and against it turned by pi, the smaller
        turned = ((boxes[pos, 6:] + target_code[pos, 6:]).abs() * w[6:]).sum(1)
        err = torch.cat([err[:, :6].sum(1, keepdim=True), torch.minimum(err[:, 6:].sum(1), turned)[:, None]], 1)
    l1 = cfg.l1_weight * err.sum() / num_pos
    return cls, l1
