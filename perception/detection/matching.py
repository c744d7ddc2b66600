"""Hungarian assignment of queries to ground truth (scipy) with focal classification and weighted L1 costs."""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from perception.detection.config import LossConfig


def focal_cost(logits: torch.Tensor, labels: torch.Tensor, cfg: LossConfig, eps: float = 1e-12) -> torch.Tensor:
    """(Q, C) logits, (G,) labels -> (Q, G) cost: focal loss of predicting the class minus that of not predicting it."""
    p = logits.sigmoid()
    a, g = cfg.focal_alpha, cfg.focal_gamma
    neg = -(1 - p + eps).log() * (1 - a) * p.pow(g)
    pos = -(p + eps).log() * a * (1 - p).pow(g)
    return pos[:, labels] - neg[:, labels]


def l1_cost(pred: torch.Tensor, target: torch.Tensor, cfg: LossConfig) -> torch.Tensor:
    """(Q, 8), (G, 8) -> (Q, G) code-weighted L1 distance (heading also against the half-turned target when
    ``cfg.heading_half_turn``, the smaller taken)."""
    w = pred.new_tensor(cfg.code_weights)
    if not cfg.heading_half_turn:
        return torch.cdist(pred * w, target * w, p=1)
    rest = torch.cdist(pred[:, :6] * w[:6], target[:, :6] * w[:6], p=1)
    head = torch.cdist(pred[:, 6:] * w[6:], target[:, 6:] * w[6:], p=1)
    turned = torch.cdist(pred[:, 6:] * w[6:], -target[:, 6:] * w[6:], p=1)
    return rest + torch.minimum(head, turned)


@torch.no_grad()
def hungarian_match(
    logits: torch.Tensor,  # (Q, C)
    boxes: torch.Tensor,  # (Q, 8)
    gt_labels: torch.Tensor,  # (G,)
    gt_code: torch.Tensor,  # (G, 8)
    cfg: LossConfig,
) -> tuple[torch.Tensor, torch.Tensor]:
    """-> (query indices (M,), gt indices (M,)), M = min(Q, G)."""
    if len(gt_labels) == 0:
        empty = torch.zeros(0, dtype=torch.long, device=logits.device)
        return empty, empty
    cost = cfg.cost_cls * focal_cost(logits, gt_labels, cfg) + cfg.cost_l1 * l1_cost(boxes, gt_code, cfg)
    c = cost.detach().cpu().double().numpy()
    c = np.nan_to_num(c, nan=1e6, posinf=1e6, neginf=-1e6)
    qi, gi = linear_sum_assignment(c)
    dev = logits.device
    return torch.as_tensor(qi, dtype=torch.long, device=dev), torch.as_tensor(gi, dtype=torch.long, device=dev)
