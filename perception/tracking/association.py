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
- DIoU: ``IoU - d^2 / c^2``; both terms only for pairs whose centre distance is below a reach that follows from the
  threshold (``_diou_gains``: far pairs have ``d^2 / c^2`` too close to 1 to pass), the others have gain 0: exact.
- GIoU: for boxes disjoint in BEV, ``GIoU = union / enclosing - 1``. Each box holds a disc of radius min(l, w) / 2 at
  its centre, so the hull of the two boxes holds the trapezoid spanned by the two discs' diameters across the centre
  line, of area ``d * (r_a + r_b)``. Hence ``GIoU_bev <= (A_a + A_b) / (d (r_a + r_b)) - 1`` and, with the enclosing
  height at least ``max(h_a, h_b)``, ``GIoU_3d <= (V_a + V_b) / (d (r_a + r_b) max(h_a, h_b)) - 1``. Pairs whose
  bound is at most the threshold are skipped; the others get the exact value.
- Centre distance: exact for every pair.
``gain_matrix_full`` computes every pair with ``perception.core.iou``; the tests check both give the same matrix.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from perception.core.iou import (
    bev_iou,
    giou_pairs,
    iou_3d,
    pairwise_diou_3d,
    pairwise_giou_3d,
    pairwise_giou_bev,
    quad_intersection_area,
)
from perception.tracking.config import Affinity, Matching


def _box_geometry(boxes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """(B, 7) -> BEV corners (B, 4, 2) (as ``bev_corners_torch``), axis-aligned extent lo (B, 3) and hi (B, 3), BEV
    half-diagonal (B,)."""
    c, s = torch.cos(boxes[:, 6:7]), torch.sin(boxes[:, 6:7])  # (B, 1)
    half = boxes[:, 3:6] * 0.5  # (B, 3) half l, w, h
    hl, hw = half[:, 0:1], half[:, 1:2]
    lx = torch.cat([hl, -hl, -hl, hl], dim=1)  # (B, 4) corner offsets along the heading
    ly = torch.cat([hw, hw, -hw, -hw], dim=1)
    corners = torch.stack([boxes[:, 0:1] + c * lx - s * ly, boxes[:, 1:2] + s * lx + c * ly], dim=-1)
    ac, as_ = c.abs(), s.abs()
    ext = torch.cat([hl * ac + hw * as_, hl * as_ + hw * ac, half[:, 2:3]], dim=1)  # (B, 3) axis-aligned half extent
    return corners, boxes[:, :3] - ext, boxes[:, :3] + ext, half[:, :2].norm(dim=1)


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


def _diou_bound_factor(thresholds: torch.Tensor) -> torch.Tensor:
    """(N,) thresholds t -> (N,) factor f such that a pair of boxes whose centres are farther apart than
    ``f (rho_a + rho_b)`` (rho: norm of a box's axis-aligned half extent) has DIoU <= t (see ``_diou_gains``)."""
    s = (-thresholds).clamp(0.0, 1.0).sqrt()  # (N,)
    f = torch.where(s < 1.0, 2.0 * s / (1.0 - s).clamp_min(1e-12), math.inf)
    return f.clamp_min(1.0) * (1.0 + 1e-6)  # a margin against rounding: the bound only admits more pairs


def _diou_gains(
    a: torch.Tensor,
    b: torch.Tensor,
    region: torch.Tensor,
    geometry: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor],
    thresholds: torch.Tensor,
) -> torch.Tensor:
    """DIoU gains of the pairs of ``region`` (N, M), exact, computing both terms only for pairs that can pass.

    A pair can have positive 3D overlap only if its centre distance is below the sum of the boxes' 3D half-diagonals,
    which are at most rho = |axis-aligned half extent|. Otherwise DIoU = -d^2 / c^2 with c the enclosing box's
    diagonal: per axis the enclosing span is at most |d_k| + 2 max(e_a,k, e_b,k), so c <= d + 2 (rho_a + rho_b) and
    -d^2 / c^2 > t (t in (-1, 0)) needs d < f (rho_a + rho_b) with f = 2 sqrt(-t) / (1 - sqrt(-t)) (f >= 1 covers the
    overlapping pairs; t <= -1 admits every pair, d < c always). Outside the bound the gain is 0, as computed in full.
    """
    n, m = a.shape[0], b.shape[0]
    corners, lo, hi = geometry[0], geometry[1], geometry[2]
    rho = (hi - lo).norm(dim=1) * 0.5  # (N + M,)
    dist = torch.cdist(a[:, :3], b[:, :3], compute_mode="donot_use_mm_for_euclid_dist")  # (N, M)
    reach = _diou_bound_factor(thresholds)[:, None] * (rho[:n, None] + rho[None, n:])  # (N, M)
    i, j = (region & (dist <= reach)).nonzero(as_tuple=True)  # (K,) candidate pairs
    jn = j + n
    ai, bj = a.index_select(0, i), b.index_select(0, j)  # (K, 7)
    d = ai[:, :3] - bj[:, :3]  # (K, 3)
    lo_i, hi_i = lo.index_select(0, i), hi.index_select(0, i)  # (K, 3)
    lo_j, hi_j = lo.index_select(0, jn), hi.index_select(0, jn)
    span = torch.maximum(hi_i, hi_j) - torch.minimum(lo_i, lo_j)  # (K, 3)
    distance_term = -(d[:, 0] ** 2 + d[:, 1] ** 2 + d[:, 2] ** 2) / (span**2).sum(-1).clamp_min(1e-9)
    inter = quad_intersection_area(corners.index_select(0, i), corners.index_select(0, jn))  # (K,)
    inter = inter * (torch.minimum(hi_i[:, 2], hi_j[:, 2]) - torch.maximum(lo_i[:, 2], lo_j[:, 2])).clamp_min(0.0)
    iou = inter / (ai[:, 3:6].prod(-1) + bj[:, 3:6].prod(-1) - inter).clamp_min(1e-9)
    gains = (distance_term + iou - thresholds.index_select(0, i)).clamp_min(0.0)
    return a.new_zeros((n, m)).index_put_((i, j), gains)


def gain_matrix(
    det_boxes: torch.Tensor,
    det_labels: torch.Tensor,
    trk_boxes: torch.Tensor,
    trk_labels: torch.Tensor,
    affinities: Sequence[Affinity],
    thresholds: torch.Tensor,
) -> torch.Tensor:
    """Gain of every detection-track pair, computing overlaps only where they can pass the threshold.

    det_boxes (N, 7), det_labels (N,), trk_boxes (M, 7), trk_labels (M,); ``affinities[c]`` is the affinity of class c
    and ``thresholds`` (N,) the threshold each detection must exceed (its class's, at its stage). Returns (N, M)
    ``max(affinity - threshold, 0)``, zero across classes.
    """
    n, m = det_boxes.shape[0], trk_boxes.shape[0]
    if n == 0 or m == 0:
        return det_boxes.new_zeros((n, m))
    a, b = det_boxes, trk_boxes
    geometry = _box_geometry(torch.cat([a, b]))  # det rows first, then tracks
    corners, lo, hi, half_diag = geometry
    same = det_labels[:, None] == trk_labels[None, :]  # (N, M)
    metrics = dict.fromkeys(affinities)

    def region_of(metric: Affinity) -> torch.Tensor:  # (N, M) same-class pairs of the classes using ``metric``
        if len(metrics) == 1:
            return same
        use = torch.tensor([am is metric for am in affinities], device=a.device)[trk_labels]  # (M,)
        return same & use[None, :]

    diou = _diou_gains(a, b, region_of(Affinity.DIOU_3D), geometry, thresholds) if Affinity.DIOU_3D in metrics else None
    others = [metric for metric in metrics if metric is not Affinity.DIOU_3D]
    if not others:
        return diou
    d = a[:, None, :3] - b[None, :, :3]  # (N, M, 3)
    d2_bev = d[..., 0] ** 2 + d[..., 1] ** 2
    may_overlap = same & (d2_bev <= (half_diag[:n, None] + half_diag[None, n:]) ** 2)
    aff = None
    for metric in others:  # distinct metrics, in class order
        region = region_of(metric)
        if metric is Affinity.CENTRE_DISTANCE:
            values = -(d2_bev + d[..., 2] ** 2).sqrt()
            aff = values if aff is None else torch.where(region, values, aff)
            continue
        if metric in (Affinity.GIOU_BEV, Affinity.GIOU_3D):
            bound = _giou_upper_bound(a, b, d2_bev, three_d=metric is Affinity.GIOU_3D)
            compute = region & (may_overlap | (bound > thresholds[:, None]))
        else:  # IoU: pairs that cannot overlap have IoU 0 <= threshold
            compute = may_overlap if len(metrics) == 1 else may_overlap & region
        i, j = compute.nonzero(as_tuple=True)
        if metric in (Affinity.GIOU_BEV, Affinity.GIOU_3D):
            values = giou_pairs(a[i], b[j], "bev" if metric is Affinity.GIOU_BEV else "3d")
        else:
            inter = quad_intersection_area(corners[i], corners[n + j])  # (K,)
            ai, bj = a[i], b[j]
            if metric is Affinity.IOU_BEV:
                values = inter / (ai[:, 3] * ai[:, 4] + bj[:, 3] * bj[:, 4] - inter).clamp_min(1e-9)
            else:
                dz = (torch.minimum(hi[i, 2], hi[n + j, 2]) - torch.maximum(lo[i, 2], lo[n + j, 2])).clamp_min(0.0)
                inter = inter * dz
                values = inter / (ai[:, 3:6].prod(-1) + bj[:, 3:6].prod(-1) - inter).clamp_min(1e-9)
        if aff is None:
            aff = torch.full((n, m), float("-inf"), dtype=a.dtype, device=a.device)
        else:
            aff = torch.where(region, float("-inf"), aff)  # this metric's pairs: -inf unless computed below
        aff = aff.index_put((i, j), values)
    # pairs outside every non-DIoU region (other classes, DIoU classes) get no gain here
    keep = same if diou is None else same & ~region_of(Affinity.DIOU_3D)
    gain = (torch.where(keep, aff, float("-inf")) - thresholds[:, None]).clamp_min(0.0)
    return gain if diou is None else gain + diou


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
        gain[rows[:, None], cols[None, :]] = (aff - thresholds[rows][:, None]).clamp_min(0.0)
    return gain


def affinity_matrix(metric: Affinity, det_boxes: torch.Tensor, trk_boxes: torch.Tensor) -> torch.Tensor:
    """Raw affinity of every detection-track pair, (N, 7) x (M, 7) -> (N, M) (one class)."""
    return _FULL_MATRIX[metric](det_boxes, trk_boxes)


def match_then_threshold(aff: np.ndarray, thresholds: np.ndarray, matching: Matching) -> tuple[np.ndarray, np.ndarray]:
    """AB3DMOT's rule (``ClassConfig.threshold_after_matching``): the assignment runs on the raw affinities (N, M) of
    every pair, then matches whose affinity is not above the detection's threshold (N,) are dropped.

    Greedy matching gives the same matches as on the thresholded gains (pairs below the threshold come last in its
    order); Hungarian does not: a pair that can never be accepted still steers which others are chosen.
    """
    if aff.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    if matching is Matching.HUNGARIAN:
        r, c = linear_sum_assignment(aff, maximize=True)
    else:
        r, c = greedy(aff - aff.min() + 1.0)  # every pair positive; the greedy order is unchanged by the shift
    keep = aff[r, c] > thresholds[r]
    order = np.argsort(r[keep])
    return r[keep][order].astype(np.int64), c[keep][order].astype(np.int64)


def hungarian(gain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Maximum-total-gain assignment over pairs of positive gain. (N, M) -> matched (det_idx, trk_idx), by det_idx."""
    rows = np.flatnonzero((gain > 0).any(axis=1))
    cols = np.flatnonzero((gain > 0).any(axis=0))
    if rows.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    sub = gain[np.ix_(rows, cols)]
    r, c = linear_sum_assignment(sub, maximize=True)
    keep = sub[r, c] > 0
    return rows[r[keep]], cols[c[keep]]


def greedy(gain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Greedy matching (largest gain first) over pairs of positive gain, by rounds of mutual best pairs.

    A pair that is the best of both its row and its column among the unmatched ones is taken by the sequential
    greedy matcher too (nothing larger competes for its detection or its track), and the largest remaining pair is
    always mutual best, so taking every mutual best pair per round gives the same matches in a few array rounds.
    """
    n, m = gain.shape
    det_out, trk_out = [], []
    g = gain.copy()
    rows = np.arange(n)
    while n and m:
        best_trk = g.argmax(axis=1)  # (N,)
        best_det = g.argmax(axis=0)  # (M,)
        mutual = (best_det[best_trk] == rows) & (g[rows, best_trk] > 0)
        if not mutual.any():
            break
        d, t = rows[mutual], best_trk[mutual]
        det_out.append(d)
        trk_out.append(t)
        g[d, :] = 0.0
        g[:, t] = 0.0
    if not det_out:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    det_idx, trk_idx = np.concatenate(det_out), np.concatenate(trk_out)
    order = np.argsort(det_idx)
    return det_idx[order], trk_idx[order]


def match(gain: np.ndarray, trk_labels: np.ndarray, matchings: Sequence[Matching]) -> tuple[np.ndarray, np.ndarray]:
    """Match with each class's matcher. Classes never share a positive-gain pair, so the matrix splits by column.

    Matching runs on the CPU (as in the original, where only the affinity matrix was on the GPU): ``gain`` (N, M) and
    ``trk_labels`` (M,) are numpy arrays; returns (det_idx, trk_idx) sorted by detection.
    """
    kinds = dict.fromkeys(matchings)
    if len(kinds) == 1:
        return (hungarian if Matching.HUNGARIAN in kinds else greedy)(gain)
    use_greedy = np.array([mt is Matching.GREEDY for mt in matchings])[trk_labels]  # (M,)
    dh, th = hungarian(np.where(use_greedy[None, :], 0.0, gain))
    dg, tg = greedy(np.where(use_greedy[None, :], gain, 0.0))
    det_idx, trk_idx = np.concatenate([dh, dg]), np.concatenate([th, tg])
    order = np.argsort(det_idx)
    return det_idx[order], trk_idx[order]
