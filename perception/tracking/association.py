"""Detection-track association: the affinity ("gain") matrix in one batched op, then Hungarian or greedy matching.

Rule (the same in the fast path, the full-matrix path and the per-object reference): a pair of the same class can
match only if its affinity is strictly above the class threshold; its *gain* is ``affinity - threshold`` and 0 for
every other pair. Hungarian maximises the total gain; greedy takes the pair of largest gain first. SimpleTrack and
AB3DMOT instead run the assignment on the raw affinities and drop matches below the threshold afterwards, so a pair
that can never be accepted still steers which others are chosen; clamping it to zero gain removes that effect, and
it is what lets the fast path below skip most pairs without changing any decision.

Fast path (``gain_matrix``): affinities are computed only where they can exceed the threshold.
- IoU: only pairs whose BEV centre distance is below the sum of their half-diagonals can overlap; the rest have
  IoU 0, which never passes a threshold >= 0 (``ClassConfig`` enforces it).
- DIoU: ``IoU - d^2 / c^2``; the distance term is cheap and computed for every pair, the IoU only for pairs that can
  overlap: the matrix is exact everywhere.
- GIoU: for boxes disjoint in BEV, ``GIoU = union / enclosing - 1``. Each box holds a disc of radius min(l, w) / 2 at
  its centre, so the hull of the two boxes holds the trapezoid spanned by the two discs' diameters across the centre
  line, of area ``d * (r_a + r_b)``. Hence ``GIoU_bev <= (A_a + A_b) / (d (r_a + r_b)) - 1`` and, with the enclosing
  height at least ``max(h_a, h_b)``, ``GIoU_3d <= (V_a + V_b) / (d (r_a + r_b) max(h_a, h_b)) - 1``. Pairs whose
  bound is at most the threshold are skipped; the others get the exact value.
- Centre distance: exact for every pair.
``gain_matrix_full`` computes every pair with ``perception.core.iou``; the tests check both give the same matrix.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from perception.core.iou import (
    bev_corners_torch,
    bev_iou,
    giou_pairs,
    iou_3d,
    iou_pairs,
    pairwise_diou_3d,
    pairwise_giou_3d,
    pairwise_giou_bev,
)
from perception.tracking.config import Affinity, Matching


def _pairwise_centre(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, 7), (M, 7) -> squared BEV and squared 3D centre distances, each (N, M)."""
    d = a[:, None, :3] - b[None, :, :3]  # (N, M, 3)
    d2_bev = d[..., 0] ** 2 + d[..., 1] ** 2
    return d2_bev, d2_bev + d[..., 2] ** 2


def _diou_distance_term(a: torch.Tensor, b: torch.Tensor, d2_3d: torch.Tensor) -> torch.Tensor:
    """d^2 / c^2 of DIoU for every pair, as in ``perception.core.iou.pairwise_diou_3d``. -> (N, M)."""
    ca, cb = bev_corners_torch(a), bev_corners_torch(b)  # (N, 4, 2), (M, 4, 2)
    lo_xy = torch.minimum(ca.amin(-2)[:, None], cb.amin(-2)[None, :])
    hi_xy = torch.maximum(ca.amax(-2)[:, None], cb.amax(-2)[None, :])
    top = torch.maximum((a[:, 2] + a[:, 5] / 2)[:, None], (b[:, 2] + b[:, 5] / 2)[None, :])
    bottom = torch.minimum((a[:, 2] - a[:, 5] / 2)[:, None], (b[:, 2] - b[:, 5] / 2)[None, :])
    diag2 = ((hi_xy - lo_xy) ** 2).sum(-1) + (top - bottom) ** 2
    return d2_3d / diag2.clamp_min(1e-9)


def _giou_upper_bound(a: torch.Tensor, b: torch.Tensor, d2_bev: torch.Tensor, three_d: bool) -> torch.Tensor:
    """Upper bound of the GIoU of pairs disjoint in BEV (see the module docstring). -> (N, M)."""
    r_a, r_b = a[:, 3:5].amin(-1) / 2, b[:, 3:5].amin(-1) / 2
    trapezoid = d2_bev.sqrt() * (r_a[:, None] + r_b[None, :])
    if three_d:
        volume = a[:, 3:6].prod(-1)[:, None] + b[:, 3:6].prod(-1)[None, :]
        height = torch.maximum(a[:, 5][:, None], b[:, 5][None, :])
        return volume / (trapezoid * height).clamp_min(1e-12) - 1.0
    area = a[:, 3] * a[:, 4]
    return (area[:, None] + (b[:, 3] * b[:, 4])[None, :]) / trapezoid.clamp_min(1e-12) - 1.0


def gain_matrix(
    det_boxes: torch.Tensor,
    det_labels: torch.Tensor,
    trk_boxes: torch.Tensor,
    trk_labels: torch.Tensor,
    affinities: Sequence[Affinity],
    thresholds: torch.Tensor,
) -> torch.Tensor:
    """Gain of every detection-track pair, computing overlaps only where they can pass the threshold.

    det_boxes (N, 7), det_labels (N,), trk_boxes (M, 7), trk_labels (M,); ``affinities[c]`` and ``thresholds[c]`` (C,)
    are the class's affinity and threshold. Returns (N, M) ``max(affinity - threshold, 0)``, zero across classes.
    """
    n, m = det_boxes.shape[0], trk_boxes.shape[0]
    if n == 0 or m == 0:
        return det_boxes.new_zeros((n, m))
    a, b = det_boxes, trk_boxes
    thr = thresholds[trk_labels]  # (M,)
    same = det_labels[:, None] == trk_labels[None, :]  # (N, M)
    d2_bev, d2_3d = _pairwise_centre(a, b)
    half_diag_a, half_diag_b = a[:, 3:5].norm(dim=-1) / 2, b[:, 3:5].norm(dim=-1) / 2
    may_overlap = same & (d2_bev <= (half_diag_a[:, None] + half_diag_b[None, :]) ** 2)
    aff = torch.full((n, m), float("-inf"), dtype=a.dtype, device=a.device)
    trk_metric = [affinities[int(c)] for c in range(len(affinities))]
    for metric in dict.fromkeys(trk_metric):  # distinct metrics, in class order
        classes = torch.tensor([i for i, am in enumerate(trk_metric) if am is metric], device=a.device)
        cols = torch.isin(trk_labels, classes)  # (M,) tracks of a class using this metric
        region = same & cols[None, :]
        if metric is Affinity.CENTRE_DISTANCE:
            aff = torch.where(region, -d2_3d.sqrt(), aff)
            continue
        if metric is Affinity.DIOU_3D:
            aff = torch.where(region, -_diou_distance_term(a, b, d2_3d), aff)
            compute = may_overlap & region
        elif metric in (Affinity.GIOU_BEV, Affinity.GIOU_3D):
            bound = _giou_upper_bound(a, b, d2_bev, three_d=metric is Affinity.GIOU_3D)
            compute = region & (may_overlap | (bound > thr[None, :]))
        else:  # IoU: pairs that cannot overlap have IoU 0 <= threshold
            compute = may_overlap & region
        i, j = compute.nonzero(as_tuple=True)
        if i.numel() == 0:
            continue
        if metric is Affinity.DIOU_3D:
            values = aff[i, j] + iou_pairs(a[i], b[j], "3d")
        elif metric is Affinity.GIOU_BEV:
            values = giou_pairs(a[i], b[j], "bev")
        elif metric is Affinity.GIOU_3D:
            values = giou_pairs(a[i], b[j], "3d")
        else:
            values = iou_pairs(a[i], b[j], "bev" if metric is Affinity.IOU_BEV else "3d")
        aff = aff.index_put((i, j), values)
    return (aff - thr[None, :]).clamp_min(0.0)


_FULL_MATRIX = {
    Affinity.IOU_BEV: bev_iou,
    Affinity.IOU_3D: iou_3d,
    Affinity.GIOU_BEV: pairwise_giou_bev,
    Affinity.GIOU_3D: pairwise_giou_3d,
    Affinity.DIOU_3D: pairwise_diou_3d,
    Affinity.CENTRE_DISTANCE: lambda a, b: -torch.cdist(a[:, :3], b[:, :3]),
}


def gain_matrix_full(
    det_boxes: torch.Tensor,
    det_labels: torch.Tensor,
    trk_boxes: torch.Tensor,
    trk_labels: torch.Tensor,
    affinities: Sequence[Affinity],
    thresholds: torch.Tensor,
) -> torch.Tensor:
    """``gain_matrix`` computed over every pair with the full N x M functions of ``perception.core.iou``."""
    n, m = det_boxes.shape[0], trk_boxes.shape[0]
    gain = det_boxes.new_zeros((n, m))
    if n == 0 or m == 0:
        return gain
    for c, metric in enumerate(affinities):
        rows = (det_labels == c).nonzero(as_tuple=True)[0]
        cols = (trk_labels == c).nonzero(as_tuple=True)[0]
        if rows.numel() == 0 or cols.numel() == 0:
            continue
        aff = _FULL_MATRIX[metric](det_boxes[rows], trk_boxes[cols])
        gain[rows[:, None], cols[None, :]] = (aff - thresholds[c]).clamp_min(0.0)
    return gain


def hungarian(gain: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Maximum-total-gain assignment over pairs of positive gain. (N, M) -> matched (det_idx, trk_idx), by det_idx."""
    g = gain.detach().cpu().numpy()
    rows = np.flatnonzero((g > 0).any(axis=1))
    cols = np.flatnonzero((g > 0).any(axis=0))
    if rows.size == 0:
        empty = torch.zeros(0, dtype=torch.long, device=gain.device)
        return empty, empty
    sub = g[np.ix_(rows, cols)]
    r, c = linear_sum_assignment(sub, maximize=True)
    keep = sub[r, c] > 0
    det_idx = torch.as_tensor(rows[r[keep]], dtype=torch.long, device=gain.device)
    trk_idx = torch.as_tensor(cols[c[keep]], dtype=torch.long, device=gain.device)
    return det_idx, trk_idx


def greedy(gain: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Greedy matching (largest gain first) over pairs of positive gain, by rounds of mutual best pairs.

    A pair that is the best of both its row and its column among the unmatched ones is taken by the sequential
    greedy matcher too (nothing larger competes for its detection or its track), and the largest remaining pair is
    always mutual best, so taking every mutual best pair per round gives the same matches in a few tensor rounds.
    """
    n, m = gain.shape
    det_out, trk_out = [], []
    g = gain.clone()
    rows = torch.arange(n, device=gain.device)
    while n and m:
        best_trk = g.argmax(dim=1)  # (N,)
        best_det = g.argmax(dim=0)  # (M,)
        mutual = (best_det[best_trk] == rows) & (g[rows, best_trk] > 0)
        if not bool(mutual.any()):
            break
        d, t = rows[mutual], best_trk[mutual]
        det_out.append(d)
        trk_out.append(t)
        g[d, :] = 0.0
        g[:, t] = 0.0
    if not det_out:
        empty = torch.zeros(0, dtype=torch.long, device=gain.device)
        return empty, empty
    det_idx, trk_idx = torch.cat(det_out), torch.cat(trk_out)
    order = torch.argsort(det_idx)
    return det_idx[order], trk_idx[order]


def match(
    gain: torch.Tensor, trk_labels: torch.Tensor, matchings: Sequence[Matching]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Match with each class's matcher. Classes never share a positive-gain pair, so the matrix splits by column."""
    kinds = dict.fromkeys(matchings)
    if len(kinds) == 1:
        return (hungarian if Matching.HUNGARIAN in kinds else greedy)(gain)
    use_greedy = torch.tensor([mt is Matching.GREEDY for mt in matchings], device=gain.device)[trk_labels]  # (M,)
    dh, th = hungarian(torch.where(use_greedy[None, :], 0.0, gain))
    dg, tg = greedy(torch.where(use_greedy[None, :], gain, 0.0))
    det_idx, trk_idx = torch.cat([dh, dg]), torch.cat([th, tg])
    order = torch.argsort(det_idx)
    return det_idx[order], trk_idx[order]
