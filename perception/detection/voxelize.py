"""Hard voxelisation: points -> (voxels with up to M points, voxel coordinates, point counts), vectorised torch.

Like mmcv's hard voxelisation: points outside the range are dropped, a voxel keeps its first M points in input order,
and voxels are kept in the order of their first point up to ``max_voxels``. Coordinates are ``[z, y, x]`` voxel
indices (spconv's order); batched coordinates prepend the sample index ``[b, z, y, x]``.
"""

from __future__ import annotations

import torch

from perception.detection.config import VoxelConfig


def _voxel_indices(points: torch.Tensor, cfg: VoxelConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """(P, F) -> in-range mask (P,), integer [x, y, z] indices (P, 3) (valid where the mask is set)."""
    lo = points.new_tensor(cfg.point_range[:3])
    vs = points.new_tensor(cfg.voxel_size)
    grid = torch.tensor(cfg.grid_size, device=points.device)
    idx = torch.floor((points[:, :3] - lo) / vs).long()  # (P, 3) x y z
    inside = ((idx >= 0) & (idx < grid)).all(dim=1)
    return inside, idx


def voxelize(
    points: torch.Tensor,  # (P, F) x y z ... in the LiDAR frame
    cfg: VoxelConfig,
    max_voxels: int,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Returns voxels (V, M, F) zero-padded, coords (V, 3) [z, y, x] long, num_points (V,) long."""
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError(f"voxelize: points must be (P, >=3), got {tuple(points.shape)}")
    m = cfg.max_points_per_voxel
    nx, ny, nz = cfg.grid_size
    inside, idx = _voxel_indices(points, cfg)
    pts = points[inside]
    idx = idx[inside]
    n_feat = points.shape[1]
    if len(pts) == 0:
        return points.new_zeros(0, m, n_feat), idx.new_zeros(0, 3), idx.new_zeros(0)
    key = (idx[:, 2] * ny + idx[:, 1]) * nx + idx[:, 0]  # (P,)
    uniq, inverse, counts = torch.unique(key, return_inverse=True, return_counts=True)
    point_order = torch.arange(len(pts), device=pts.device)
    first = torch.full((len(uniq),), len(pts), device=pts.device, dtype=torch.long)
    first = first.scatter_reduce(0, inverse, point_order, reduce="amin")
    voxel_rank = torch.argsort(first)[:max_voxels]  # voxel ids ordered by their first point
    new_id = torch.full((len(uniq),), -1, device=pts.device, dtype=torch.long)
    new_id[voxel_rank] = torch.arange(len(voxel_rank), device=pts.device)
    # slot of each point inside its voxel: rank among the voxel's points in input order
    order = torch.argsort(inverse, stable=True)
    starts = torch.cumsum(counts, 0) - counts
    slot = torch.empty_like(order)
    slot[order] = point_order - starts[inverse[order]]
    vid = new_id[inverse]
    keep = (vid >= 0) & (slot < m)
    voxels = points.new_zeros(len(voxel_rank), m, n_feat)
    voxels[vid[keep], slot[keep]] = pts[keep]
    u = uniq[voxel_rank]
    coords = torch.stack([u // (nx * ny), (u // nx) % ny, u % nx], dim=1)  # (V, 3) z y x
    return voxels, coords, counts[voxel_rank].clamp(max=m)


def voxelize_ref(points: torch.Tensor, cfg: VoxelConfig, max_voxels: int):
    """Readable per-point loop with the same semantics as :func:`voxelize` (for tests)."""
    m = cfg.max_points_per_voxel
    inside, idx = _voxel_indices(points, cfg)
    table: dict[tuple[int, int, int], list[int]] = {}
    for i in range(len(points)):
        if not inside[i]:
            continue
        x, y, z = (int(v) for v in idx[i])
        key = (z, y, x)
        if key not in table:
            if len(table) >= max_voxels:
                continue
            table[key] = []
        if len(table[key]) < m:
            table[key].append(i)
    voxels = points.new_zeros(len(table), m, points.shape[1])
    coords = torch.zeros(len(table), 3, dtype=torch.long)
    counts = torch.zeros(len(table), dtype=torch.long)
    for v, (key, rows) in enumerate(table.items()):
        voxels[v, : len(rows)] = points[rows]
        coords[v] = torch.tensor(key)
        counts[v] = len(rows)
    return voxels, coords, counts


def voxelize_batch(points_list: list[torch.Tensor], cfg: VoxelConfig, max_voxels: int):
    """Voxelise each sample; returns voxels (V, M, F), coords (V, 4) [b, z, y, x], num_points (V,)."""
    vox, crd, cnt = [], [], []
    for b, pts in enumerate(points_list):
        v, c, n = voxelize(pts[:, : cfg.point_features], cfg, max_voxels)
        vox.append(v)
        crd.append(torch.cat([c.new_full((len(c), 1), b), c], dim=1))
        cnt.append(n)
    return torch.cat(vox), torch.cat(crd), torch.cat(cnt)
