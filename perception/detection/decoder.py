"""DETR-like decoder: learned reference points, query position embedding, post-norm layers
(self-attention -> cross fusion (MDA / global / bilinear) -> FFN) and a detection head per layer."""

from __future__ import annotations

import math

import torch
from torch import nn

from perception.detection.config import Fusion, UniMTConfig
from perception.detection.fusion_baselines import BilinearFusion, GlobalAttentionFusion
from perception.detection.mda import MDA, project_points

BOX_CODE = 8  # x, y, z (m), log l, log w, log h, sin yaw, cos yaw


def inverse_sigmoid(x: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    x = x.clamp(eps, 1 - eps)
    return torch.log(x / (1 - x))


def sine_embedding(xy: torch.Tensor, d: int, temperature: float = 10000.0) -> torch.Tensor:
    """(..., 2) in [0, 1] -> (..., d) sine/cosine embedding (d/2 per coordinate)."""
    half = d // 2
    dim_t = temperature ** (2 * (torch.arange(half // 2, device=xy.device, dtype=xy.dtype)) / half)
    pos = xy[..., None] * 2 * math.pi / dim_t  # (..., 2, half/2)
    emb = torch.cat([pos.sin(), pos.cos()], -1)  # (..., 2, half)
    return emb.flatten(-2)


class QueryPosition(nn.Module):
    """query_pos = MLP(BEV sine embedding of the reference point) + sum over cameras of MLP(its image ray)."""

    def __init__(self, cfg: UniMTConfig):
        super().__init__()
        d = cfg.decoder.d_model
        self.d = d
        self.use_camera = cfg.use_camera
        self.image_hw = cfg.image.image_hw
        r = cfg.voxel.point_range
        self.register_buffer("origin", torch.tensor(r[:3]), persistent=False)
        self.register_buffer("size", torch.tensor(r[3:]) - torch.tensor(r[:3]), persistent=False)
        self.bev = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, d))
        if self.use_camera:
            self.ray = nn.Sequential(nn.Linear(3, d), nn.ReLU(), nn.Linear(d, d))

    def forward(self, ref: torch.Tensor, lidar2img: torch.Tensor) -> torch.Tensor:  # ref (B, Q, 3) -> (B, Q, d)
        pos = self.bev(sine_embedding(ref[..., :2], self.d))
        if self.use_camera:
            pts = (self.origin + ref * self.size)[:, :, None]
            uv, valid = project_points(pts, lidar2img, self.image_hw)  # (B, J, Q, 1, 2)
            v = valid[..., 0, None].to(uv.dtype)
            ray = torch.cat([uv[:, :, :, 0].clamp(0, 1), v], -1) * v  # (B, J, Q, 3)
            pos = pos + (self.ray(ray) * v).sum(1)
        return pos


class DecoderLayer(nn.Module):
    def __init__(self, cfg: UniMTConfig, bev_channels: int):
        super().__init__()
        dc = cfg.decoder
        d = dc.d_model
        self.self_attn = nn.MultiheadAttention(d, dc.num_heads, dropout=dc.dropout, batch_first=True)
        if dc.fusion is Fusion.MDA:
            self.cross = MDA(cfg, bev_channels)
        elif dc.fusion is Fusion.GLOBAL:
            self.cross = GlobalAttentionFusion(cfg, bev_channels)
        else:
            self.cross = BilinearFusion(cfg, bev_channels)
        self.ffn = nn.Sequential(nn.Linear(d, dc.ffn_dim), nn.ReLU(), nn.Dropout(dc.dropout), nn.Linear(dc.ffn_dim, d))
        self.norms = nn.ModuleList([nn.LayerNorm(d) for _ in range(3)])
        self.dropout = nn.Dropout(dc.dropout)

    def forward(self, query, query_pos, ref, bev, images, lidar2img, attn_mask=None):
        x = query + query_pos
        sa, _ = self.self_attn(x, x, query, attn_mask=attn_mask, need_weights=False)
        query = self.norms[0](query + self.dropout(sa))
        query = self.norms[1](self.cross(query, query_pos, ref, bev, images, lidar2img))
        return self.norms[2](query + self.dropout(self.ffn(query)))


class DetectionHead(nn.Module):
    """(B, Q, d) -> class logits (B, Q, C), box code (B, Q, 8) in metres with the centre around the reference."""

    def __init__(self, cfg: UniMTConfig):
        super().__init__()
        d = cfg.decoder.d_model
        self.cls = nn.Sequential(nn.Linear(d, d), nn.LayerNorm(d), nn.ReLU(), nn.Linear(d, cfg.num_classes))
        nn.init.constant_(self.cls[-1].bias, -2.19)  # prior probability 0.1
        self.reg = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, BOX_CODE))
        r = cfg.voxel.point_range
        self.register_buffer("origin", torch.tensor(r[:3]), persistent=False)
        self.register_buffer("size", torch.tensor(r[3:]) - torch.tensor(r[:3]), persistent=False)

    def forward(self, query, ref):
        raw = self.reg(query)
        centre = torch.sigmoid(raw[..., :3] + inverse_sigmoid(ref)) * self.size + self.origin
        return self.cls(query), torch.cat([centre, raw[..., 3:]], -1)


class Decoder(nn.Module):
    def __init__(self, cfg: UniMTConfig, bev_channels: int):
        super().__init__()
        dc = cfg.decoder
        self.d = dc.d_model
        self.ref_points = nn.Embedding(dc.num_queries, 3)
        nn.init.uniform_(self.ref_points.weight, 0.0, 1.0)
        self.query_pos = QueryPosition(cfg)
        self.layers = nn.ModuleList([DecoderLayer(cfg, bev_channels) for _ in range(dc.num_layers)])
        self.heads = nn.ModuleList([DetectionHead(cfg) for _ in range(dc.num_layers)])
        self.refine = dc.refine_references

    def forward(self, bev, images, lidar2img, extra_ref=None, attn_mask=None):
        """bev (B, Cb, Y, X), images [(B*J, d, H, W)] x3 (or []), lidar2img (B, J, 4, 4);
        extra_ref (B, Ndn, 3) denoising reference points placed before the learned ones; attn_mask (B*heads, T, T).
        Returns per layer (logits (B, T, C), boxes (B, T, 8))."""
        b = bev.shape[0]
        ref = self.ref_points.weight[None].expand(b, -1, -1)
        if extra_ref is not None:
            ref = torch.cat([extra_ref, ref], 1)
        query = bev.new_zeros(b, ref.shape[1], self.d)  # content queries start at zero
        pos = self.query_pos(ref, lidar2img)
        outs = []
        for layer, head in zip(self.layers, self.heads, strict=True):
            query = layer(query, pos, ref, bev, images, lidar2img, attn_mask)
            logits, boxes = head(query, ref)
            outs.append((logits, boxes))
            if self.refine:  # the next layer samples around this layer's centre (no gradient through the reference)
                ref = ((boxes[..., :3] - head.origin) / head.size).clamp(0.0, 1.0).detach()
        return outs
