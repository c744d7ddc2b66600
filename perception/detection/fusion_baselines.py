"""The decoder fusions MDA is compared with in the paper's ablation: global attention and bilinear sampling."""

from __future__ import annotations

import torch
from torch import nn

from perception.detection.config import UniMTConfig
from perception.detection.mda import bilinear_sample, project_points


class GlobalAttentionFusion(nn.Module):
    """Queries attend to every BEV cell and every image cell (CMT-like), with learned position embeddings."""

    def __init__(self, cfg: UniMTConfig, bev_channels: int):
        super().__init__()
        d = cfg.decoder.d_model
        self.use_camera = cfg.use_camera
        self.multi_scale = cfg.decoder.multi_scale
        self.bev_value = nn.Linear(bev_channels, d)
        self.bev_pos = nn.Sequential(nn.Linear(2, d), nn.ReLU(), nn.Linear(d, d))
        self.img_pos = nn.Sequential(nn.Linear(4, d), nn.ReLU(), nn.Linear(d, d))
        self.attn = nn.MultiheadAttention(d, cfg.decoder.num_heads, dropout=cfg.decoder.dropout, batch_first=True)
        self.dropout = nn.Dropout(cfg.decoder.dropout)

    @staticmethod
    def _grid(h: int, w: int, device) -> torch.Tensor:
        ys, xs = torch.meshgrid(torch.arange(h, device=device), torch.arange(w, device=device), indexing="ij")
        return torch.stack([(xs + 0.5) / w, (ys + 0.5) / h], -1).reshape(-1, 2).float()  # (H*W, 2)

    def forward(self, query, query_pos, ref, bev, images, lidar2img):
        b, cb, hb, wb = bev.shape
        keys = [self.bev_value(bev.flatten(2).transpose(1, 2)) + self.bev_pos(self._grid(hb, wb, bev.device))]
        if self.use_camera:
            j = lidar2img.shape[1]
            for f in images if self.multi_scale else [images[1]]:
                _, c, h, w = f.shape
                g = self._grid(h, w, f.device)
                cam = torch.arange(j, device=f.device).float().repeat_interleave(h * w)[:, None] / max(j - 1, 1)
                pos = torch.cat([g.repeat(j, 1), cam, torch.full_like(cam, h / f.shape[-2])], 1)
                keys.append(f.view(b, j, c, h * w).permute(0, 1, 3, 2).reshape(b, j * h * w, c) + self.img_pos(pos))
        kv = torch.cat(keys, 1)
        out, _ = self.attn(query + query_pos, kv, kv, need_weights=False)
        return query + self.dropout(out)


class BilinearFusion(nn.Module):
    """Features sampled at the reference point only (BEV, and images averaged over levels and seeing cameras),
    concatenated with the query and passed through an MLP."""

    def __init__(self, cfg: UniMTConfig, bev_channels: int):
        super().__init__()
        d = cfg.decoder.d_model
        self.use_camera = cfg.use_camera
        self.multi_scale = cfg.decoder.multi_scale
        self.image_hw = cfg.image.image_hw
        r = cfg.voxel.point_range
        self.register_buffer("origin", torch.tensor(r[:3]), persistent=False)
        self.register_buffer("size", torch.tensor(r[3:]) - torch.tensor(r[:3]), persistent=False)
        c_in = d + bev_channels + (d if self.use_camera else 0)
        self.mlp = nn.Sequential(nn.Linear(c_in, 2 * d), nn.ReLU(), nn.Linear(2 * d, d))
        self.dropout = nn.Dropout(cfg.decoder.dropout)

    def forward(self, query, query_pos, ref, bev, images, lidar2img):
        b, q, d = query.shape
        parts = [query, bilinear_sample(bev, ref[..., :2]).transpose(1, 2)]  # (B, Q, Cb)
        if self.use_camera:
            j = lidar2img.shape[1]
            pts = (self.origin + ref * self.size)[:, :, None]  # (B, Q, 1, 3)
            uv, valid = project_points(pts, lidar2img, self.image_hw)
            levels = images if self.multi_scale else [images[1]]
            s = torch.stack([bilinear_sample(f, uv.flatten(0, 1)) for f in levels]).mean(0)  # (B*J, d, Q, 1)
            s = s.view(b, j, d, q) * valid[..., 0][:, :, None].to(s.dtype)
            n = valid[..., 0].sum(1).clamp(min=1)[:, None]  # (B, 1, Q)
            parts.append((s.sum(1) / n).transpose(1, 2))
        return query + self.dropout(self.mlp(torch.cat(parts, -1)))
