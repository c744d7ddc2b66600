"""Rotated box overlap: BEV and 3D IoU, GIoU and DIoU, pairwise and batched in torch.

The fast path (``pairwise_bev_intersection``) intersects every pair of rotated rectangles at once: the intersection
polygon's vertices are the corners of each box inside the other plus the crossings of their edges (at most 8 of 24
candidates); candidates are sorted by angle about their mean and the area follows from the shoelace formula. Invalid
candidates are replaced by a valid vertex of the same pair, which adds zero area. Works on any device and dtype
(float64 recommended for scoring). ``reference_bev_intersection`` below is the readable per-pair Sutherland-Hodgman
version the tests compare against.

Boxes follow ``perception.core.boxes``: ``(N, 7) [x, y, z, l, w, h, yaw]``, z at the box centre.
"""

from __future__ import annotations

import numpy as np
import torch

_EPS = 1e-9


def _as_tensor(boxes) -> torch.Tensor:
    if isinstance(boxes, torch.Tensor):
        return boxes
    return torch.as_tensor(np.asarray(boxes, dtype=np.float64))


def bev_corners_torch(boxes: torch.Tensor) -> torch.Tensor:
    """(..., 7) -> (..., 4, 2) corners, counter-clockwise (same order as ``boxes.bev_corners``)."""
    c, s = torch.cos(boxes[..., 6]), torch.sin(boxes[..., 6])
    hl, hw = boxes[..., 3] / 2, boxes[..., 4] / 2
    lx = torch.stack([hl, -hl, -hl, hl], dim=-1)
    ly = torch.stack([hw, hw, -hw, -hw], dim=-1)
    x = boxes[..., 0:1] + c[..., None] * lx - s[..., None] * ly
    y = boxes[..., 1:2] + s[..., None] * lx + c[..., None] * ly
    return torch.stack([x, y], dim=-1)


def _inside(points: torch.Tensor, corners: torch.Tensor) -> torch.Tensor:
    """points (..., P, 2) inside convex CCW polygon corners (..., 4, 2) -> (..., P) bool (boundary included)."""
    a = corners  # (..., 4, 2)
    b = torch.roll(corners, shifts=-1, dims=-2)
    edge = (b - a)[..., None, :, :]  # (..., 1, 4, 2)
    rel = points[..., :, None, :] - a[..., None, :, :]  # (..., P, 4, 2)
    cross = edge[..., 0] * rel[..., 1] - edge[..., 1] * rel[..., 0]  # (..., P, 4)
    scale = torch.linalg.vector_norm(edge, dim=-1).clamp_min(_EPS)
    return (cross / scale >= -1e-7).all(dim=-1)


def _edge_crossings(ca: torch.Tensor, cb: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Crossings of the 4 edges of A with the 4 edges of B: (..., 16, 2) points and (..., 16) validity."""
    a0 = ca[..., :, None, :]  # (..., 4, 1, 2)
    a1 = torch.roll(ca, -1, dims=-2)[..., :, None, :]
    b0 = cb[..., None, :, :]  # (..., 1, 4, 2)
    b1 = torch.roll(cb, -1, dims=-2)[..., None, :, :]
    da, db = a1 - a0, b1 - b0
    denom = da[..., 0] * db[..., 1] - da[..., 1] * db[..., 0]  # (..., 4, 4)
    diff = b0 - a0
    t = (diff[..., 0] * db[..., 1] - diff[..., 1] * db[..., 0]) / torch.where(denom.abs() < _EPS, 1.0, denom)
    u = (diff[..., 0] * da[..., 1] - diff[..., 1] * da[..., 0]) / torch.where(denom.abs() < _EPS, 1.0, denom)
    valid = (denom.abs() >= _EPS) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    pts = a0 + t[..., None] * da
    shape = pts.shape[:-3] + (16,)
    return pts.reshape(shape + (2,)), valid.reshape(shape)


def pairwise_bev_intersection(boxes_a, boxes_b) -> torch.Tensor:
    """Intersection areas of rotated BEV rectangles. boxes_a (N, 7), boxes_b (M, 7) -> (N, M)."""
    a, b = _as_tensor(boxes_a), _as_tensor(boxes_b)
    b = b.to(a)
    n, m = a.shape[0], b.shape[0]
    if n == 0 or m == 0:
        return a.new_zeros((n, m))
    ca = bev_corners_torch(a)[:, None].expand(n, m, 4, 2)  # (N, M, 4, 2)
    cb = bev_corners_torch(b)[None, :].expand(n, m, 4, 2)
    return _polygon_intersection_area(ca, cb)


def bev_intersection_pairs(boxes_a, boxes_b) -> torch.Tensor:
    """Intersection areas of aligned pairs: boxes_a (K, 7), boxes_b (K, 7) -> (K,).

    Use this with a candidate list (e.g. pairs whose centres are closer than the sum of their half-diagonals) when most
    pairs of a large N x M set cannot overlap.
    """
    a, b = _as_tensor(boxes_a), _as_tensor(boxes_b)
    b = b.to(a)
    if a.shape != b.shape:
        raise ValueError(f"aligned pairs need equal shapes, got {tuple(a.shape)} and {tuple(b.shape)}")
    if a.shape[0] == 0:
        return a.new_zeros((0,))
    return _polygon_intersection_area(bev_corners_torch(a), bev_corners_torch(b))


def iou_pairs(boxes_a, boxes_b, mode: str = "bev") -> torch.Tensor:
    """IoU of aligned pairs (K, 7), (K, 7) -> (K,); mode 'bev' or '3d'."""
    a, b = _as_tensor(boxes_a), _as_tensor(boxes_b)
    b = b.to(a)
    inter = bev_intersection_pairs(a, b)
    if mode == "bev":
        union = a[:, 3] * a[:, 4] + b[:, 3] * b[:, 4] - inter
    elif mode == "3d":
        lo = torch.maximum(a[:, 2] - a[:, 5] / 2, b[:, 2] - b[:, 5] / 2)
        hi = torch.minimum(a[:, 2] + a[:, 5] / 2, b[:, 2] + b[:, 5] / 2)
        inter = inter * (hi - lo).clamp_min(0.0)
        union = a[:, 3:6].prod(-1) + b[:, 3:6].prod(-1) - inter
    else:
        raise ValueError(f"mode must be 'bev' or '3d', got {mode!r}")
    return inter / union.clamp_min(_EPS)


def giou_pairs(boxes_a, boxes_b, mode: str = "bev") -> torch.Tensor:
    """Generalised IoU of aligned pairs (K, 7), (K, 7) -> (K,); mode 'bev' (as ``pairwise_giou_bev``) or '3d' (as
    ``pairwise_giou_3d``: enclosing volume = BEV hull area x enclosing height)."""
    a, b = _as_tensor(boxes_a), _as_tensor(boxes_b)
    b = b.to(a)
    if a.shape != b.shape:
        raise ValueError(f"aligned pairs need equal shapes, got {tuple(a.shape)} and {tuple(b.shape)}")
    if mode not in ("bev", "3d"):
        raise ValueError(f"mode must be 'bev' or '3d', got {mode!r}")
    if a.shape[0] == 0:
        return a.new_zeros((0,))
    ca, cb = bev_corners_torch(a), bev_corners_torch(b)  # (K, 4, 2)
    inter = _polygon_intersection_area(ca, cb)
    hull = _convex_hull_area(torch.cat([ca, cb], dim=-2))
    if mode == "bev":
        union = a[:, 3] * a[:, 4] + b[:, 3] * b[:, 4] - inter
        return inter / union.clamp_min(_EPS) - (hull - union) / hull.clamp_min(_EPS)
    top = torch.maximum(a[:, 2] + a[:, 5] / 2, b[:, 2] + b[:, 5] / 2)
    bottom = torch.minimum(a[:, 2] - a[:, 5] / 2, b[:, 2] - b[:, 5] / 2)
    overlap = (
        torch.minimum(a[:, 2] + a[:, 5] / 2, b[:, 2] + b[:, 5] / 2)
        - torch.maximum(a[:, 2] - a[:, 5] / 2, b[:, 2] - b[:, 5] / 2)
    ).clamp_min(0.0)
    inter = inter * overlap
    union = a[:, 3:6].prod(-1) + b[:, 3:6].prod(-1) - inter
    enclosing = hull * (top - bottom)
    return inter / union.clamp_min(_EPS) - (enclosing - union) / enclosing.clamp_min(_EPS)


def _polygon_intersection_area(ca: torch.Tensor, cb: torch.Tensor) -> torch.Tensor:
    """Area of the intersection of convex CCW quads ca, cb of shape (..., 4, 2) -> (...)."""
    a_in_b = _inside(ca, cb)  # (..., 4)
    b_in_a = _inside(cb, ca)
    cross_pts, cross_ok = _edge_crossings(ca, cb)
    pts = torch.cat([ca, cb, cross_pts], dim=-2)  # (..., 24, 2)
    ok = torch.cat([a_in_b, b_in_a, cross_ok], dim=-1)  # (..., 24)
    count = ok.sum(dim=-1)
    okf = ok.to(pts.dtype)
    centre = (pts * okf[..., None]).sum(dim=-2) / count.clamp_min(1)[..., None].to(pts.dtype)
    rel = pts - centre[..., None, :]
    angle = torch.atan2(rel[..., 1], rel[..., 0])
    angle = torch.where(ok, angle, torch.full_like(angle, 10.0))  # invalid candidates sort last
    order = torch.argsort(angle, dim=-1)
    rel_sorted = torch.gather(rel, -2, order[..., None].expand_as(rel))
    ok_sorted = torch.gather(ok, -1, order)
    # replace invalid (trailing) vertices by the first vertex: they then add zero area
    first = rel_sorted[..., :1, :].expand_as(rel_sorted)
    rel_sorted = torch.where(ok_sorted[..., None], rel_sorted, first)
    nxt = torch.roll(rel_sorted, -1, dims=-2)
    area = 0.5 * (rel_sorted[..., 0] * nxt[..., 1] - rel_sorted[..., 1] * nxt[..., 0]).sum(dim=-1)
    return torch.where(count >= 3, area.clamp_min(0.0), torch.zeros_like(area))


def _inside_parts_of_edges(ca: torch.Tensor, cb: torch.Tensor, count_shared: torch.Tensor) -> torch.Tensor:
    """Shoelace terms of the parts of quad A's edges that lie inside convex quad B. (K, 4, 2), (K, 4, 2) -> (K,).

    Each edge ``p + t d`` (t in [0, 1]) is clipped against B's four half-planes ``cross(e_k, q - b_k) >= 0``
    (Cyrus-Beck). An edge lying on the line of one of B's edges is kept only when ``count_shared`` (K,) is set for
    its pair and both run the same way, so a boundary shared by A and B is counted once and boxes touching from
    outside add nothing.
    """
    d = torch.roll(ca, -1, dims=1) - ca  # (K, 4, 2) A's edge vectors
    e = torch.roll(cb, -1, dims=1) - cb  # (K, 4, 2) B's edge vectors
    rel = ca[:, :, None, :] - cb[:, None, :, :]  # (K, 4a, 4b, 2)
    ex, ey = e[:, None, :, 0], e[:, None, :, 1]  # (K, 1, 4b)
    num = ex * rel[..., 1] - ey * rel[..., 0]  # (K, 4a, 4b): f_k(0)
    den = ex * d[:, :, None, 1] - ey * d[:, :, None, 0]  # (K, 4a, 4b): df_k/dt
    t = -num / torch.where(den == 0, 1.0, den)
    t_enter = torch.where(den > 0, t, -1.0).amax(-1).clamp_min(0.0)  # (K, 4a)
    t_exit = torch.where(den < 0, t, 2.0).amin(-1).clamp_max(1.0)
    shared_ok = ((ex * d[:, :, None, 0] + ey * d[:, :, None, 1]) > 0) & count_shared[:, None, None]
    parallel_out = (den == 0) & ((num < 0) | ((num == 0) & ~shared_ok))
    keep = (t_exit > t_enter) & ~parallel_out.any(-1)
    q0 = ca + t_enter[..., None] * d
    q1 = ca + t_exit[..., None] * d
    term = q0[..., 0] * q1[..., 1] - q0[..., 1] * q1[..., 0]
    return torch.where(keep, term, 0.0).sum(-1)


def quad_intersection_area(corners_a: torch.Tensor, corners_b: torch.Tensor) -> torch.Tensor:
    """Intersection areas of convex CCW quads (K, 4, 2), (K, 4, 2) -> (K,), for callers that hold the corners
    (``bev_corners_torch``) of many boxes and index pairs of them.

    Sort-free: by Green's theorem the area is half the sum of the shoelace terms of the intersection's boundary,
    which is made of the parts of A's edges inside B and of B's edges inside A (Cyrus-Beck clipping of each edge).
    Same values as ``bev_intersection_pairs`` (tested), in about half the tensor operations.
    """
    origin = corners_a.mean(dim=1, keepdim=True)  # a local origin limits cancellation in the shoelace terms
    ca, cb = corners_a - origin, corners_b - origin
    k = ca.shape[0]
    # A's edges inside B (shared boundaries counted here) and B's inside A, as one batch of 2K quad pairs
    count_shared = torch.arange(2 * k, device=ca.device) < k
    parts = _inside_parts_of_edges(torch.cat([ca, cb]), torch.cat([cb, ca]), count_shared)  # (2K,)
    twice = parts[:k] + parts[k:]
    return (0.5 * twice).clamp_min(0.0)


def _vertical_overlap(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(N, 7), (M, 7) -> (N, M) overlap of the z extents."""
    a_lo, a_hi = a[:, 2] - a[:, 5] / 2, a[:, 2] + a[:, 5] / 2
    b_lo, b_hi = b[:, 2] - b[:, 5] / 2, b[:, 2] + b[:, 5] / 2
    lo = torch.maximum(a_lo[:, None], b_lo[None, :])
    hi = torch.minimum(a_hi[:, None], b_hi[None, :])
    return (hi - lo).clamp_min(0.0)


def bev_iou(boxes_a, boxes_b) -> torch.Tensor:
    """(N, 7), (M, 7) -> (N, M) rotated IoU in the x-y plane."""
    a, b = _as_tensor(boxes_a), _as_tensor(boxes_b)
    b = b.to(a)
    inter = pairwise_bev_intersection(a, b)
    area_a, area_b = a[:, 3] * a[:, 4], b[:, 3] * b[:, 4]
    union = area_a[:, None] + area_b[None, :] - inter
    return inter / union.clamp_min(_EPS)


def iou_3d(boxes_a, boxes_b) -> torch.Tensor:
    """(N, 7), (M, 7) -> (N, M) 3D IoU: BEV intersection times vertical overlap over the volume union."""
    a, b = _as_tensor(boxes_a), _as_tensor(boxes_b)
    b = b.to(a)
    inter = pairwise_bev_intersection(a, b) * _vertical_overlap(a, b)
    vol_a, vol_b = a[:, 3] * a[:, 4] * a[:, 5], b[:, 3] * b[:, 4] * b[:, 5]
    union = vol_a[:, None] + vol_b[None, :] - inter
    return inter / union.clamp_min(_EPS)


def _convex_hull_area(points: torch.Tensor) -> torch.Tensor:
    """Area of the convex hull of (..., P, 2) points, P small (8 corners of two boxes).

    Every ordered pair (i, j) with no point strictly to the right of i->j is a counter-clockwise hull edge. For each
    point the farthest such j is kept (collinear points on a hull edge are skipped, as are duplicate points), and the
    shoelace terms of those edges sum to the hull area.
    """
    p = points
    rel = p[..., None, :, :] - p[..., :, None, :]  # (..., P, P, 2): p_j - p_i
    # cross((p_j - p_i), (p_k - p_i)) for all k
    d = p[..., None, None, :, :] - p[..., :, None, None, :]  # (..., P, 1, P, 2): p_k - p_i
    cross = rel[..., :, :, None, 0] * d[..., 1] - rel[..., :, :, None, 1] * d[..., 0]  # (..., P, P, P)
    length = torch.linalg.vector_norm(rel, dim=-1)  # (..., P, P)
    is_edge = (cross >= -1e-9 * (1 + length[..., None])).all(dim=-1) & (length > 1e-9)
    # hull area = sum over hull edges of the shoelace term; duplicate collinear edges are removed by keeping, for each
    # start point, only the edge to the farthest point (collinear points then contribute consistently).
    length_masked = torch.where(is_edge, length, torch.full_like(length, -1.0))
    j = length_masked.argmax(dim=-1)  # (..., P)
    has_edge = is_edge.any(dim=-1)
    pj = torch.gather(p, -2, j[..., None].expand(p.shape))
    term = p[..., 0] * pj[..., 1] - p[..., 1] * pj[..., 0]
    # only points that start a maximal hull edge and are not in the interior of another hull edge count
    start = has_edge & _not_inside_edge(p, pj, has_edge) & ~_duplicate_of_earlier(p)
    return 0.5 * (term * start.to(term.dtype)).sum(dim=-1)


def _duplicate_of_earlier(p: torch.Tensor) -> torch.Tensor:
    """(..., P) True for points equal (within 1e-12) to a point of lower index."""
    d = torch.linalg.vector_norm(p[..., :, None, :] - p[..., None, :, :], dim=-1)  # (..., P, P)
    n = p.shape[-2]
    earlier = torch.ones(n, n, dtype=torch.bool, device=p.device).tril(-1)  # [i, k]: k < i
    return ((d <= 1e-12) & earlier).any(dim=-1)


def _not_inside_edge(p: torch.Tensor, pj: torch.Tensor, has_edge: torch.Tensor) -> torch.Tensor:
    """(..., P) True for points that are not strictly inside some other point's maximal hull edge."""
    a = p[..., :, None, :]  # edge start i
    b = pj[..., :, None, :]  # edge end
    q = p[..., None, :, :]  # candidate k
    ab = b - a
    aq = q - a
    cross = ab[..., 0] * aq[..., 1] - ab[..., 1] * aq[..., 0]
    dot = (aq * ab).sum(-1)
    len2 = (ab * ab).sum(-1)
    strictly_inside = (cross.abs() <= 1e-9 * (1 + len2)) & (dot > 1e-12) & (dot < len2 - 1e-12)
    strictly_inside = strictly_inside & has_edge[..., :, None]
    return ~strictly_inside.any(dim=-2)


def _all_pairs(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, 7), (M, 7) -> both (N * M, 7), row i * M + j holding the pair (a_i, b_j)."""
    n, m, d = a.shape[0], b.shape[0], a.shape[1]
    return a[:, None].expand(n, m, d).reshape(-1, d), b[None].expand(n, m, d).reshape(-1, d)


def pairwise_giou_bev(boxes_a, boxes_b) -> torch.Tensor:
    """Generalised IoU in BEV: IoU - (hull - union) / hull, in [-1, 1]. (N, 7), (M, 7) -> (N, M)."""
    a, b = _as_tensor(boxes_a), _as_tensor(boxes_b)
    b = b.to(a)
    return giou_pairs(*_all_pairs(a, b), mode="bev").reshape(a.shape[0], b.shape[0])


def pairwise_giou_3d(boxes_a, boxes_b) -> torch.Tensor:
    """3D GIoU as in SimpleTrack: volumes, with the enclosing volume = BEV hull area x enclosing height."""
    a, b = _as_tensor(boxes_a), _as_tensor(boxes_b)
    b = b.to(a)
    return giou_pairs(*_all_pairs(a, b), mode="3d").reshape(a.shape[0], b.shape[0])


def pairwise_diou_3d(boxes_a, boxes_b) -> torch.Tensor:
    """3D DIoU: IoU_3d - d^2 / c^2 with the centre distance d in x, y, z (the released code used dl instead of dz)
    and c the diagonal of the axis-aligned box enclosing both boxes' corners."""
    a, b = _as_tensor(boxes_a), _as_tensor(boxes_b)
    b = b.to(a)
    n, m = a.shape[0], b.shape[0]
    if n == 0 or m == 0:
        return a.new_zeros((n, m))
    iou = iou_3d(a, b)
    centre_d2 = ((a[:, None, :3] - b[None, :, :3]) ** 2).sum(-1)
    ca, cb = bev_corners_torch(a), bev_corners_torch(b)  # (N, 4, 2), (M, 4, 2)
    lo_xy = torch.minimum(ca.amin(-2)[:, None], cb.amin(-2)[None, :])
    hi_xy = torch.maximum(ca.amax(-2)[:, None], cb.amax(-2)[None, :])
    top = torch.maximum((a[:, 2] + a[:, 5] / 2)[:, None], (b[:, 2] + b[:, 5] / 2)[None, :])
    bottom = torch.minimum((a[:, 2] - a[:, 5] / 2)[:, None], (b[:, 2] - b[:, 5] / 2)[None, :])
    diag2 = ((hi_xy - lo_xy) ** 2).sum(-1) + (top - bottom) ** 2
    return iou - centre_d2 / diag2.clamp_min(_EPS)


# ---------------------------------------------------------------------------------------------------------------------
# Reference implementation (readable, per pair, numpy): for tests and as the definition.


def _clip_polygon(subject: list[np.ndarray], a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
    """Sutherland-Hodgman: keep the part of the polygon on the left of the directed edge a->b."""

    def side(p):
        return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])

    out: list[np.ndarray] = []
    for i, cur in enumerate(subject):
        prev = subject[i - 1]
        s_cur, s_prev = side(cur), side(prev)
        if s_cur >= 0:
            if s_prev < 0:
                out.append(prev + (cur - prev) * (s_prev / (s_prev - s_cur)))
            out.append(cur)
        elif s_prev >= 0:
            out.append(prev + (cur - prev) * (s_prev / (s_prev - s_cur)))
    return out


def _shoelace(poly: list[np.ndarray]) -> float:
    if len(poly) < 3:
        return 0.0
    p = np.asarray(poly)
    return 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - p[:, 1] * np.roll(p[:, 0], -1)))


def reference_bev_intersection(box_a: np.ndarray, box_b: np.ndarray) -> float:
    """Intersection area of two rotated rectangles by polygon clipping."""
    from perception.core.boxes import bev_corners

    ca = bev_corners(np.asarray(box_a, dtype=np.float64)[None])[0]
    cb = bev_corners(np.asarray(box_b, dtype=np.float64)[None])[0]
    poly = [p for p in ca]
    for i in range(4):
        poly = _clip_polygon(poly, cb[i], cb[(i + 1) % 4])
        if not poly:
            return 0.0
    return max(_shoelace(poly), 0.0)


def reference_iou(box_a: np.ndarray, box_b: np.ndarray, mode: str = "bev") -> float:
    """IoU of one pair; mode 'bev' or '3d'. Readable definition used by the tests."""
    box_a, box_b = np.asarray(box_a, dtype=np.float64), np.asarray(box_b, dtype=np.float64)
    inter = reference_bev_intersection(box_a, box_b)
    if mode == "bev":
        union = box_a[3] * box_a[4] + box_b[3] * box_b[4] - inter
        return inter / union
    if mode != "3d":
        raise ValueError(f"mode must be 'bev' or '3d', got {mode!r}")
    lo = max(box_a[2] - box_a[5] / 2, box_b[2] - box_b[5] / 2)
    hi = min(box_a[2] + box_a[5] / 2, box_b[2] + box_b[5] / 2)
    inter *= max(hi - lo, 0.0)
    union = np.prod(box_a[3:6]) + np.prod(box_b[3:6]) - inter
    return inter / union
