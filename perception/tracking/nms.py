"""Optional same-class non-maximum suppression of detections before tracking (BEV IoU), batched.

Greedy NMS keeps a box iff no *kept* box of higher rank (score, then lower index) overlaps it above the threshold.
That definition has a unique solution; ``nms_keep`` reaches it by fixed-point rounds over the candidate pairs
(boxes of rank < k are final after k rounds, usually 2-3 rounds in all), with overlaps computed only for pairs whose
centres are closer than the sum of their half-diagonals. ``reference_nms_keep`` is the sequential loop.
"""

from __future__ import annotations

import numpy as np
import torch

from perception.core.iou import iou_pairs, reference_iou


def _ranks(scores: torch.Tensor) -> torch.Tensor:
    """Rank 0 = highest score; ties go to the lower index."""
    order = torch.argsort(-scores, stable=True)
    ranks = torch.empty_like(order)
    ranks[order] = torch.arange(order.numel(), device=scores.device)
    return ranks


def nms_keep(boxes: torch.Tensor, scores: torch.Tensor, labels: torch.Tensor, thresholds: torch.Tensor) -> torch.Tensor:
    """boxes (N, 7), scores (N,), labels (N,), thresholds (C,) BEV IoU per class (NaN: no NMS) -> keep (N,) bool."""
    n = boxes.shape[0]
    keep = torch.ones(n, dtype=torch.bool, device=boxes.device)
    if n < 2:
        return keep
    thr = thresholds[labels]  # (N,)
    active = ~torch.isnan(thr)
    d2 = ((boxes[:, None, :2] - boxes[None, :, :2]) ** 2).sum(-1)
    half_diag = boxes[:, 3:5].norm(dim=-1) / 2
    ranks = _ranks(scores)
    # candidate (i, j): j ranks above i, same class with NMS on, close enough to overlap
    cand = (labels[:, None] == labels[None, :]) & active[:, None] & (ranks[None, :] < ranks[:, None])
    cand &= d2 <= (half_diag[:, None] + half_diag[None, :]) ** 2
    i, j = cand.nonzero(as_tuple=True)
    if i.numel() == 0:
        return keep
    over = iou_pairs(boxes[i], boxes[j], "bev") > thr[i]
    i, j = i[over], j[over]
    while True:
        suppressed = torch.zeros(n, dtype=torch.bool, device=boxes.device)
        suppressed[i[keep[j]]] = True
        new_keep = ~suppressed
        if torch.equal(new_keep, keep):
            return keep
        keep = new_keep


def reference_nms_keep(boxes: np.ndarray, scores: np.ndarray, labels: np.ndarray, thresholds) -> np.ndarray:
    """Sequential greedy NMS per class, one pair at a time. thresholds[c] is None or NaN for no NMS."""
    n = len(boxes)
    keep = np.ones(n, dtype=bool)
    order = np.argsort(-np.asarray(scores), kind="stable")
    kept: list[int] = []
    for i in order:
        thr = thresholds[int(labels[i])]
        if thr is None or np.isnan(thr):
            continue
        for j in kept:
            if labels[j] == labels[i] and reference_iou(boxes[i], boxes[j], "bev") > thr:
                keep[i] = False
                break
        if keep[i]:
            kept.append(i)
    return keep
