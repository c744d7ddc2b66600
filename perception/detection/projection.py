"""Geometry of the two MME branches: voxel centres, projection into cameras, and the Image-to-LiDAR assignment."""

from __future__ import annotations

import torch


def cell_centres(
    xyz: torch.Tensor,  # (N, 3) long [x, y, z] cells
    point_range: tuple[float, ...],  # m, x0 y0 z0 x1 y1 z1
    grid: tuple[int, int, int],  # (X, Y, Z) cells covering the range
) -> torch.Tensor:  # (N, 3) metres
    lo = torch.tensor(point_range[:3], dtype=torch.float32, device=xyz.device)
    size = torch.tensor(point_range[3:], dtype=torch.float32, device=xyz.device) - lo
    return lo + (xyz.float() + 0.5) * size / torch.tensor(grid, dtype=torch.float32, device=xyz.device)


def project(
    pts: torch.Tensor,  # (N, 3) LiDAR frame
    lidar2img: torch.Tensor,  # (N, J, 4, 4) per point, per camera
) -> tuple[torch.Tensor, torch.Tensor]:
    """-> uv (N, J, 2) pixels, depth (N, J) metres along the optical axis."""
    hom = torch.cat([pts, pts.new_ones(len(pts), 1)], dim=1)  # (N, 4)
    cam = torch.einsum("njab,nb->nja", lidar2img.to(pts.dtype), hom)  # (N, J, 4)
    depth = cam[..., 2]
    uv = cam[..., :2] / depth.clamp(min=1e-5).unsqueeze(-1)
    return uv, depth


def with_neighbours(
    xyz: torch.Tensor,  # (N, 3) long
    batch: torch.Tensor,  # (N,) long
    grid: tuple[int, int, int],
) -> tuple[torch.Tensor, torch.Tensor]:
    """Non-empty cells and their 26 immediate neighbours inside the grid, unique per sample."""
    r = torch.arange(-1, 2, device=xyz.device)
    offs = torch.stack(torch.meshgrid(r, r, r, indexing="ij"), dim=-1).reshape(-1, 3)  # (27, 3)
    cand = (xyz[:, None] + offs[None]).reshape(-1, 3)
    cb = batch[:, None].expand(-1, 27).reshape(-1)
    g = torch.tensor(grid, device=xyz.device)
    ok = ((cand >= 0) & (cand < g)).all(1)
    cand, cb = cand[ok], cb[ok]
    key = ((cb * g[0] + cand[:, 0]) * g[1] + cand[:, 1]) * g[2] + cand[:, 2]
    key = torch.unique(key)
    z = key % g[2]
    y = (key // g[2]) % g[1]
    x = (key // (g[2] * g[1])) % g[0]
    return torch.stack([x, y, z], dim=1), key // (g[0] * g[1] * g[2])


def i2l_assign(
    uv: torch.Tensor,  # (M, J, 2) candidate projections, pixels
    depth: torch.Tensor,  # (M, J)
    cand_batch: torch.Tensor,  # (M,)
    num_cameras: int,
    patch_hw: tuple[int, int],  # (H16, W16) patches
    stride: int,  # pixels per patch
    radius: float,  # patches, <= 1
    k: int,  # candidates considered per patch
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """For each image patch, the front-most of its ``k`` nearest projected candidates within ``radius``.

    Returns ``patch`` (P,) flat ids ``((b * J + j) * H16 + v) * W16 + u`` of the patches that found one, ``cand`` (P,)
    the chosen candidate, ``offset`` (P, 2) |du|, |dv| in patches between the patch centre and its projection.
    """
    h16, w16 = patch_hw
    m, j = depth.shape
    p = uv / stride  # (M, J, 2) patch units; patch (u, v) has its centre at (u + 0.5, v + 0.5)
    valid = (depth > 1e-3) & (p[..., 0] >= 0) & (p[..., 0] < w16) & (p[..., 1] >= 0) & (p[..., 1] < h16)
    ci, cj = torch.nonzero(valid, as_tuple=True)
    pc = p[ci, cj]  # (T, 2)
    dc = depth[ci, cj]
    base = torch.floor(pc).long()
    r = torch.arange(-1, 2, device=uv.device)
    offs = torch.stack(torch.meshgrid(r, r, indexing="ij"), dim=-1).reshape(-1, 2)  # (9, 2)
    cells = base[:, None] + offs[None]  # (T, 9, 2)
    delta = pc[:, None] - (cells.float() + 0.5)  # (T, 9, 2)
    dist = delta.norm(dim=-1)
    inside = (cells[..., 0] >= 0) & (cells[..., 0] < w16) & (cells[..., 1] >= 0) & (cells[..., 1] < h16)
    keep = inside & (dist <= radius)
    t_idx, o_idx = torch.nonzero(keep, as_tuple=True)
    cell = cells[t_idx, o_idx]
    cam = cand_batch[ci[t_idx]] * num_cameras + cj[t_idx]
    patch = (cam * h16 + cell[:, 1]) * w16 + cell[:, 0]
    d = dist[t_idx, o_idx]
    # rank of each entry among its patch's entries by distance: sort by distance, then stably by patch
    o1 = torch.argsort(d, stable=True)
    o2 = o1[torch.argsort(patch[o1], stable=True)]
    ps = patch[o2]
    uniq, counts = torch.unique_consecutive(ps, return_counts=True)
    starts = torch.cumsum(counts, 0) - counts
    rank = torch.arange(len(ps), device=uv.device) - torch.repeat_interleave(starts, counts)
    near = o2[rank < k]  # entries among the k nearest of their patch
    # front-most among them: sort by depth, then stably by patch, take the first of each patch
    dn = dc[t_idx[near]]
    n1 = near[torch.argsort(dn, stable=True)]
    n2 = n1[torch.argsort(patch[n1], stable=True)]
    first = torch.ones(len(n2), dtype=torch.bool, device=uv.device)
    first[1:] = patch[n2][1:] != patch[n2][:-1]
    win = n2[first]
    return patch[win], ci[t_idx[win]], delta[t_idx[win], o_idx[win]].abs()


def l2i_assign(
    centres: torch.Tensor,  # (N, 3) voxel centres, LiDAR frame
    lidar2img: torch.Tensor,  # (N, J, 4, 4) of each voxel's sample
    image_hw: tuple[int, int],  # (H, W) pixels
    stride: int,  # pixels per patch
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """LiDAR-to-Image: the (voxel, camera) pairs whose projection falls inside the image, in front of the camera.

    Returns voxel indices (T,), camera indices (T,) and the patch column u (T,) and row v (T,) it falls in.
    """
    h, w = image_hw
    uv, depth = project(centres, lidar2img)  # (N, J, 2), (N, J)
    ok = (depth > 1e-3) & (uv[..., 0] >= 0) & (uv[..., 0] < w) & (uv[..., 1] >= 0) & (uv[..., 1] < h)
    vi, vj = torch.nonzero(ok, as_tuple=True)
    pu = (uv[vi, vj, 0] / stride).long().clamp(max=w // stride - 1)
    pv = (uv[vi, vj, 1] / stride).long().clamp(max=h // stride - 1)
    return vi, vj, pu, pv
