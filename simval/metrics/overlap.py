"""Overlaps of boxes grouped by frame, computed only for pairs that can overlap.

Scoring compares every truth box with every prediction *of the same frame*. Over thousands of frames that is a
ragged set of small N x M blocks; here all blocks are enumerated at once as aligned pairs (``same_frame_pairs``),
pairs whose BEV centre distance exceeds the sum of the half-diagonals are dropped (they cannot overlap), and the
IoU of the rest comes from ``perception.core.iou.iou_pairs`` in float64, in chunks.
"""

from __future__ import annotations

import numpy as np
import torch

from perception.core.iou import bev_intersection_pairs, iou_pairs

CHUNK = 200_000  # pairs per iou_pairs call (bounds the temporary memory to ~100 MB)


def same_frame_pairs(frame_a: np.ndarray, frame_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All index pairs (i, j) with ``frame_a[i] == frame_b[j]``. (A,), (B,) int keys -> (K,), (K,) indices."""
    frame_a = np.asarray(frame_a, dtype=np.int64)
    frame_b = np.asarray(frame_b, dtype=np.int64)
    if len(frame_a) == 0 or len(frame_b) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    order_b = np.argsort(frame_b, kind="stable")
    sorted_b = frame_b[order_b]
    start = np.searchsorted(sorted_b, frame_a, side="left")  # (A,)
    count = np.searchsorted(sorted_b, frame_a, side="right") - start
    ia = np.repeat(np.arange(len(frame_a)), count)
    within = np.arange(len(ia)) - np.repeat(np.cumsum(count) - count, count)
    ib = order_b[np.repeat(start, count) + within]
    return ia, ib


def reference_same_frame_pairs(frame_a: np.ndarray, frame_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Readable double loop defining ``same_frame_pairs`` (for tests)."""
    pairs = [(i, j) for i in range(len(frame_a)) for j in range(len(frame_b)) if frame_a[i] == frame_b[j]]
    if not pairs:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    arr = np.asarray(pairs, dtype=np.int64)
    return arr[:, 0], arr[:, 1]


def nearby_same_frame_pairs(
    frame_a: np.ndarray, xy_a: np.ndarray, frame_b: np.ndarray, xy_b: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Same-frame pairs whose BEV centres are closer than ``radius``: (ia, ib), each (K,).

    Equal to ``same_frame_pairs`` filtered by distance, but only the 3 x 3 neighbouring cells of a grid of cell size
    ``radius`` are paired, so crowded frames do not cost N x M.
    """
    xy_a = np.asarray(xy_a, np.float64).reshape(-1, 2)
    xy_b = np.asarray(xy_b, np.float64).reshape(-1, 2)
    if len(xy_a) == 0 or len(xy_b) == 0 or not np.isfinite(radius) or radius <= 0:
        ia, ib = same_frame_pairs(frame_a, frame_b)
        if np.isfinite(radius) and len(ia):
            keep = np.hypot(*(xy_a[ia] - xy_b[ib]).T) < radius
            ia, ib = ia[keep], ib[keep]
        return ia, ib
    ca = np.floor(xy_a / radius).astype(np.int64)
    cb = np.floor(xy_b / radius).astype(np.int64)
    lo = np.minimum(ca.min(0), cb.min(0)) - 1
    size = np.maximum(ca.max(0), cb.max(0)) + 2 - lo  # cells per axis, with a margin for the neighbour offsets
    fa, fb = np.asarray(frame_a, np.int64), np.asarray(frame_b, np.int64)

    def key(frame, cells):
        c = cells - lo
        return (frame * size[0] + c[:, 0]) * size[1] + c[:, 1]

    kb = key(fb, cb)
    parts_a, parts_b = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            ia, ib = same_frame_pairs(key(fa, ca + [dx, dy]), kb)
            keep = np.hypot(xy_a[ia, 0] - xy_b[ib, 0], xy_a[ia, 1] - xy_b[ib, 1]) < radius
            parts_a.append(ia[keep])
            parts_b.append(ib[keep])
    return np.concatenate(parts_a), np.concatenate(parts_b)


def pair_iou(boxes_a: np.ndarray, boxes_b: np.ndarray, mode: str = "3d") -> np.ndarray:
    """IoU of aligned pairs (K, 7), (K, 7) -> (K,) float64; pairs that cannot overlap get 0 without clipping."""
    boxes_a = np.asarray(boxes_a, dtype=np.float64)
    boxes_b = np.asarray(boxes_b, dtype=np.float64)
    out = np.zeros(len(boxes_a))
    if len(boxes_a) == 0:
        return out
    half_diag_a = 0.5 * np.hypot(boxes_a[:, 3], boxes_a[:, 4])
    half_diag_b = 0.5 * np.hypot(boxes_b[:, 3], boxes_b[:, 4])
    dist = np.hypot(boxes_a[:, 0] - boxes_b[:, 0], boxes_a[:, 1] - boxes_b[:, 1])
    near = np.flatnonzero(dist < half_diag_a + half_diag_b)
    for s in range(0, len(near), CHUNK):
        idx = near[s : s + CHUNK]
        with torch.no_grad():
            out[idx] = iou_pairs(torch.from_numpy(boxes_a[idx]), torch.from_numpy(boxes_b[idx]), mode=mode).numpy()
    return out


def _aabb(boxes: np.ndarray) -> np.ndarray:
    """(N, 7) -> (N, 4) [x_min, x_max, y_min, y_max] of the rotated BEV rectangles."""
    c, s = np.abs(np.cos(boxes[:, 6])), np.abs(np.sin(boxes[:, 6]))
    hx = 0.5 * (boxes[:, 3] * c + boxes[:, 4] * s)
    hy = 0.5 * (boxes[:, 3] * s + boxes[:, 4] * c)
    return np.stack([boxes[:, 0] - hx, boxes[:, 0] + hx, boxes[:, 1] - hy, boxes[:, 1] + hy], axis=1)


def may_reach_iou(boxes_a: np.ndarray, boxes_b: np.ndarray, ia: np.ndarray, ib: np.ndarray, min_iou: float):
    """(K,) bool: pairs (ia, ib) whose BEV or 3D IoU can reach ``min_iou`` > 0 (a necessary condition, cheap).

    Both IoUs >= t imply a BEV intersection >= t * max(area_a, area_b) (for 3D: the vertical overlap is at most the
    smaller height), and the BEV intersection is at most that of the boxes' axis-aligned bounding rectangles.
    Per-box quantities are computed once and only scalars are gathered per pair.
    """
    a, b = np.asarray(boxes_a, np.float64).reshape(-1, 7), np.asarray(boxes_b, np.float64).reshape(-1, 7)
    ra, rb = _aabb(a), _aabb(b)
    ox = np.minimum(ra[ia, 1], rb[ib, 1]) - np.maximum(ra[ia, 0], rb[ib, 0])
    oy = np.minimum(ra[ia, 3], rb[ib, 3]) - np.maximum(ra[ia, 2], rb[ib, 2])
    need = min_iou * np.maximum((a[:, 3] * a[:, 4])[ia], (b[:, 3] * b[:, 4])[ib])
    return (ox > 0) & (oy > 0) & (np.clip(ox, 0, None) * np.clip(oy, 0, None) >= need * (1.0 - 1e-9))


def pair_iou_bev_3d(boxes_a: np.ndarray, boxes_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """BEV and 3D IoU of aligned pairs (K, 7), (K, 7) from one BEV intersection per pair -> (K,), (K,)."""
    a, b = np.asarray(boxes_a, np.float64), np.asarray(boxes_b, np.float64)
    inter = np.zeros(len(a))
    for s in range(0, len(a), CHUNK):
        with torch.no_grad():
            inter[s : s + CHUNK] = bev_intersection_pairs(
                torch.from_numpy(a[s : s + CHUNK]), torch.from_numpy(b[s : s + CHUNK])
            ).numpy()
    area_a, area_b = a[:, 3] * a[:, 4], b[:, 3] * b[:, 4]
    bev = inter / np.maximum(area_a + area_b - inter, 1e-9)
    lo = np.maximum(a[:, 2] - a[:, 5] / 2, b[:, 2] - b[:, 5] / 2)
    hi = np.minimum(a[:, 2] + a[:, 5] / 2, b[:, 2] + b[:, 5] / 2)
    inter3 = inter * np.clip(hi - lo, 0, None)
    iou3 = inter3 / np.maximum(area_a * a[:, 5] + area_b * b[:, 5] - inter3, 1e-9)
    return bev, iou3


def frame_pair_iou(
    frame_a: np.ndarray, boxes_a: np.ndarray, frame_b: np.ndarray, boxes_b: np.ndarray, mode: str = "3d"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Same-frame pairs with their IoU: (ia, ib, iou), each (K,). Pairs with zero overlap are dropped.

    IoUs are clipped at 1: identical boxes come out a rounding step above it, which would put a perfect tracker's
    MOTP / LocA above 100 % and its 1 - IoU distances below 0.
    """
    ia, ib = same_frame_pairs(frame_a, frame_b)
    iou = pair_iou(np.asarray(boxes_a)[ia].reshape(-1, 7), np.asarray(boxes_b)[ib].reshape(-1, 7), mode)
    iou = np.minimum(iou, 1.0)
    keep = iou > 0
    return ia[keep], ib[keep], iou[keep]


def box_iou_2d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 4), (M, 4) axis-aligned ``[x1, y1, x2, y2]`` boxes -> (N, M) IoU (no +1 pixel convention)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    w = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    h = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    inter = w * h
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
