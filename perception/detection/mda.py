"""3D Multi-modal Deformable Attention (paper, Eqs. 5-9) and the bilinear lookups it is built on.

Each query predicts K metric 3D offsets (shared across heads) around its reference point. The points are sampled
bilinearly on the BEV map (weights from the query, softmax over K per head) and, projected with each camera's
lidar2img, on every image level (weights from query + MLP(camera parameters), softmax over levels x points per head;
points behind or outside a camera get zero weight). Views are summed; [image, BEV] -> Linear -> dropout -> + identity.

Fix of the released code: BEV sampling coordinates are normalised as ``(p - origin) / size`` on a copy (the released
code divided by the range without subtracting the origin, in place, so the image projection used scaled points).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from perception.detection.config import UniMTConfig


def bilinear_sample(fmap: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
    """Bilinear lookup at normalised positions: fmap (B, C, H, W), xy (B, ..., 2) in [0, 1] (x along W, pixel-area
    convention: 0 = left edge of the first cell) -> (B, C, ...). Outside the map reads zeros."""
    b, c = fmap.shape[:2]
    shape = xy.shape[1:-1]
    grid = (xy.reshape(b, -1, 1, 2) * 2.0 - 1.0).to(fmap.dtype)
    out = F.grid_sample(fmap, grid, mode="bilinear", padding_mode="zeros", align_corners=False)  # (B, C, P, 1)
    return out.view(b, c, *shape)


def bilinear_lookup_ref(fmap: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
    """Readable reference of :func:`bilinear_sample` for one map: fmap (C, H, W), xy (P, 2) in [0, 1] -> (C, P)."""
    c, h, w = fmap.shape
    out = fmap.new_zeros(c, len(xy))
    for i, (x, y) in enumerate(xy.tolist()):
        px, py = x * w - 0.5, y * h - 0.5  # continuous pixel coordinates, cell centres at integers
        x0, y0 = int(torch.floor(torch.tensor(px))), int(torch.floor(torch.tensor(py)))
        for xi, yi in ((x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1)):
            wgt = (1 - abs(px - xi)) * (1 - abs(py - yi))
            if 0 <= xi < w and 0 <= yi < h:
                out[:, i] += wgt * fmap[:, yi, xi]
    return out


def camera_features(lidar2img: torch.Tensor, image_hw: tuple[int, int]) -> torch.Tensor:
    """(B, J, 4, 4) -> (B, J, 12) the top 3x4 of lidar2img with the u, v rows scaled to the image size."""
    h, w = image_hw
    m = lidar2img[:, :, :3, :].clone()
    m[:, :, 0] /= w
    m[:, :, 1] /= h
    return m.flatten(2)


def project_points(pts: torch.Tensor, lidar2img: torch.Tensor, image_hw: tuple[int, int]):
    """pts (B, Q, K, 3) metric, lidar2img (B, J, 4, 4) -> uv normalised (B, J, Q, K, 2), valid (B, J, Q, K)."""
    h, w = image_hw
    hom = torch.cat([pts, torch.ones_like(pts[..., :1])], -1)
    cam = torch.einsum("bjxy,bqky->bjqkx", lidar2img.to(pts.dtype), hom)
    depth = cam[..., 2]
    uv = cam[..., :2] / depth.clamp(min=1e-5).unsqueeze(-1)
    uv = uv / uv.new_tensor([w, h])
    valid = (depth > 1e-3) & (uv > 0).all(-1) & (uv < 1).all(-1)
    return uv, valid


class MDA(nn.Module):
    def __init__(self, cfg: UniMTConfig, bev_channels: int):
        super().__init__()
        dc = cfg.decoder
        d = dc.d_model
        self.heads, self.points = dc.num_heads, dc.num_points
        self.levels = 3 if dc.multi_scale else 1
        self.use_camera = cfg.use_camera
        self.image_hw = cfg.image.image_hw
        r = cfg.voxel.point_range
        self.register_buffer("origin", torch.tensor(r[:3]), persistent=False)
        self.register_buffer("size", torch.tensor(r[3:]) - torch.tensor(r[:3]), persistent=False)
        self.offsets = nn.Linear(d, self.points * 3)
        nn.init.zeros_(self.offsets.weight)
        nn.init.uniform_(self.offsets.bias, -dc.offset_init, dc.offset_init)
        self.bev_weights = nn.Linear(d, self.heads * self.points)
        self.bev_value = nn.Linear(bev_channels, d)
        if self.use_camera:
            self.cam_embed = nn.Sequential(nn.Linear(12, 64), nn.ReLU(), nn.Linear(64, d), nn.LayerNorm(d))
            self.img_weights = nn.Linear(d, self.heads * self.levels * self.points)
            self.img_value = nn.Linear(d, d)
        self.out_proj = nn.Linear(2 * d if self.use_camera else d, d)
        self.dropout = nn.Dropout(dc.dropout)

    def sampling_points(self, query: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
        """query (B, Q, d), ref (B, Q, 3) normalised -> (B, Q, K, 3) metric sampling points (Eq. 5)."""
        b, q, _ = query.shape
        ref_m = self.origin + ref * self.size
        return ref_m[:, :, None] + self.offsets(query).view(b, q, self.points, 3)

    def forward(self, query, query_pos, ref, bev, images, lidar2img):
        # query (B, Q, d); ref (B, Q, 3) in [0, 1]; bev (B, Cb, Y, X); images [(B*J, d, H, W)]; lidar2img (B, J, 4, 4)
        b, q, d = query.shape
        m, k = self.heads, self.points
        qp = query + query_pos
        pts = self.sampling_points(qp, ref)  # (B, Q, K, 3)
        bev_xy = (pts[..., :2] - self.origin[:2]) / self.size[:2]  # copy, origin subtracted
        bev_v = self.bev_value(bev.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)  # value projection on the map, as in
        v = bilinear_sample(bev_v, bev_xy).permute(0, 2, 3, 1)  # Deformable DETR: (B, Q, K, d)
        a = self.bev_weights(qp).view(b, q, m, k).softmax(-1)
        v_pc = torch.einsum("bqkmc,bqmk->bqmc", v.view(b, q, k, m, d // m), a).reshape(b, q, d)
        if not self.use_camera:
            return query + self.dropout(self.out_proj(v_pc))
        j = lidar2img.shape[1]
        uv, valid = project_points(pts, lidar2img, self.image_hw)  # (B, J, Q, K, 2), (B, J, Q, K)
        uv_flat = uv.flatten(0, 1)  # (B*J, Q, K, 2)
        levels = images if self.levels == 3 else [images[1]]
        values = [self.img_value(f.permute(0, 2, 3, 1)).permute(0, 3, 1, 2) for f in levels]
        samp = torch.stack([bilinear_sample(f, uv_flat) for f in values], 1)  # (B*J, L, d, Q, K)
        samp = samp.permute(0, 3, 1, 4, 2).reshape(b, j, q, self.levels, k, m, d // m)
        e = self.cam_embed(camera_features(lidar2img, self.image_hw))  # (B, J, d)
        w = self.img_weights(qp[:, None] + e[:, :, None]).view(b, j, q, m, self.levels * k).softmax(-1)
        w = w.view(b, j, q, m, self.levels, k) * valid[:, :, :, None, None, :].to(w.dtype)
        v_img = torch.einsum("bjqlkmc,bjqmlk->bqmc", samp, w).reshape(b, q, d)  # summed over views
        return query + self.dropout(self.out_proj(torch.cat([v_img, v_pc], -1)))
