"""Multi-modal Mamba Encoder (paper, Sec. MME): LiDAR-to-Image and Image-to-LiDAR branches over MM-Blocks.

Tokens are sparse features with integer cell coordinates ``xyz (N, 3) [x, y, z]`` and a sample index ``batch (N,)``.

- L2I: voxel centres are projected into every camera; voxels that land inside an image become 2D tokens
  ``(j * W16 + u, v, 0)`` beside all stride-16 patch tokens; MM-Layers with window [13, 13, 1] run over the set; the
  patch outputs replace the stride-16 map and the voxels receive the mean update of their projections.
- I2L: non-empty voxels and their empty neighbours are candidates; each patch takes the 3D cell of the front-most of
  its 3 nearest projected candidates within a radius (``projection.i2l_assign``); |du|, |dv| are embedded and added;
  patch tokens join the voxel tokens in a LION-style block (MM-Layers, patch merging down, MM-Layer, patch expanding
  up with skips) and shifted MM-Layers; patch outputs return to the stride-16 map. Before the block, the top voxels by
  activation spawn empty diagonal neighbours (diffusion).
Position embeddings are computed at each resolution from that resolution's coordinates (the released decoder reused the
full-resolution ones).
"""

from __future__ import annotations

import torch
from torch import nn

from perception.detection.config import MMEConfig, UniMTConfig
from perception.detection.mamba import MambaLayer
from perception.detection.projection import cell_centres, i2l_assign, l2i_assign, project, with_neighbours
from perception.detection.serialization import Partition, group_indices, serialization_index


class MMBlock(nn.Module):
    """Serialise (one partition), group, add the position embedding, BiMamba layer, scatter back."""

    def __init__(self, d: int, cfg: MMEConfig, window, group: int, partition: Partition, shift: bool):
        super().__init__()
        self.window, self.group, self.partition, self.shift = tuple(window), group, partition, shift
        self.pos = nn.Sequential(nn.Linear(3, d), nn.LayerNorm(d), nn.ReLU(), nn.Linear(d, d))
        self.layer = MambaLayer(d, cfg.d_state, cfg.d_conv, cfg.expand, cfg.dt_rank, cfg.drop_path)

    def forward(self, feats, xyz, batch, batch_size: int, grid: tuple[int, int, int]) -> torch.Tensor:
        # feats (N, C), xyz (N, 3) long, batch (N,) long
        if len(feats) == 0:
            return feats
        norm = xyz.float() / xyz.new_tensor(grid).float()
        x = feats + self.pos(norm)
        seq = serialization_index(xyz, batch, self.window, grid, self.partition, self.shift)
        gather, primary = group_indices(seq, batch, batch_size, self.group)
        groups = x[gather].view(-1, self.group, x.shape[1])  # (K, G, C)
        out = self.layer(groups).flatten(0, 1)  # (K * G, C)
        return x.index_copy(0, gather[primary], out[primary])


class MMLayer(nn.Module):
    """An X-partition block followed by a Y-partition block."""

    def __init__(self, d: int, cfg: MMEConfig, window, group: int, shift: bool = False):
        super().__init__()
        self.blocks = nn.ModuleList([MMBlock(d, cfg, window, group, p, shift) for p in (Partition.X, Partition.Y)])

    def forward(self, feats, xyz, batch, batch_size, grid):
        for block in self.blocks:
            feats = block(feats, xyz, batch, batch_size, grid)
        return feats


def merge_cells(xyz, batch, grid, scale) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, tuple[int, int, int]]:
    """Cells -> coarser cells ``xyz // scale``: (unique xyz (M, 3), batch (M,), inverse (N,), coarse grid)."""
    s = xyz.new_tensor(scale)
    low = xyz // s
    g = tuple(-(-gi // si) for gi, si in zip(grid, scale, strict=True))
    key = ((batch * g[0] + low[:, 0]) * g[1] + low[:, 1]) * g[2] + low[:, 2]
    uniq, inverse = torch.unique(key, return_inverse=True)
    z = uniq % g[2]
    y = (uniq // g[2]) % g[1]
    x = (uniq // (g[2] * g[1])) % g[0]
    return torch.stack([x, y, z], 1), uniq // (g[0] * g[1] * g[2]), inverse, g


class PatchMerge(nn.Module):
    """Mean of the tokens falling into one coarse cell, then LayerNorm + Linear."""

    def __init__(self, d: int):
        super().__init__()
        self.norm = nn.LayerNorm(d)
        self.proj = nn.Linear(d, d)

    def forward(self, feats, inverse, m: int):
        s = feats.new_zeros(m, feats.shape[1]).index_add(0, inverse, feats)
        n = feats.new_zeros(m).index_add(0, inverse, feats.new_ones(len(feats)))
        return self.proj(self.norm(s / n[:, None]))


class PatchExpand(nn.Module):
    """Coarse tokens back to their fine tokens (gather by the merge inverse), added to the skip."""

    def __init__(self, d: int):
        super().__init__()
        self.norm = nn.LayerNorm(d)
        self.proj = nn.Linear(d, d)

    def forward(self, coarse, inverse, skip):
        return skip + self.proj(self.norm(coarse))[inverse]


def diffuse(feats, xyz, batch, grid, ratio: float):
    """Top ``ratio`` tokens by activation spawn zero-feature tokens at (x +- 1, y +- 1), new cells only."""
    if ratio <= 0 or len(feats) == 0:
        return feats, xyz, batch
    k = max(1, int(len(feats) * ratio))
    top = torch.topk(feats.detach().abs().sum(1), k).indices
    offs = xyz.new_tensor([[1, 1, 0], [1, -1, 0], [-1, 1, 0], [-1, -1, 0]])
    new = (xyz[top][:, None] + offs[None]).reshape(-1, 3)
    nb = batch[top][:, None].expand(-1, 4).reshape(-1)
    g = xyz.new_tensor(grid)
    ok = ((new >= 0) & (new < g)).all(1)
    new, nb = new[ok], nb[ok]

    def key(c, b):
        return ((b * g[0] + c[:, 0]) * g[1] + c[:, 1]) * g[2] + c[:, 2]

    kn = key(new, nb)
    kn_u, first = _unique_first(kn)
    fresh = ~torch.isin(kn_u, key(xyz, batch))
    idx = first[fresh]
    return (
        torch.cat([feats, feats.new_zeros(len(idx), feats.shape[1])]),
        torch.cat([xyz, new[idx]]),
        torch.cat([batch, nb[idx]]),
    )


def _unique_first(key: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    uniq, inverse = torch.unique(key, return_inverse=True)
    first = torch.full((len(uniq),), len(key), dtype=torch.long, device=key.device)
    first = first.scatter_reduce(0, inverse, torch.arange(len(key), device=key.device), reduce="amin")
    return uniq, first


class MultiModalMambaEncoder(nn.Module):
    def __init__(self, cfg: UniMTConfig):
        super().__init__()
        m, d = cfg.mme, cfg.decoder.d_model
        self.cfg = cfg
        self.stride = 16
        if m.l2i:
            self.l2i_layers = nn.ModuleList(
                [MMLayer(d, m, m.l2i_window, m.l2i_group, shift=i % 2 == 1) for i in range(m.l2i_layers)]
            )
        if m.i2l:
            self.patch_conv = nn.Conv2d(d, d, 3, padding=1)
            self.offset_embed = nn.Sequential(nn.Linear(2, d), nn.ReLU(), nn.Linear(d, d))
            levels = len(m.i2l_down_scales)
            self.down = nn.ModuleList([MMLayer(d, m, m.i2l_window, m.i2l_group) for _ in range(levels)])
            self.merge = nn.ModuleList([PatchMerge(d) for _ in range(levels)])
            self.mid = MMLayer(d, m, m.i2l_window, m.i2l_group)
            self.expand = nn.ModuleList([PatchExpand(d) for _ in range(levels)])
            self.up = nn.ModuleList([MMLayer(d, m, m.i2l_window, m.i2l_group) for _ in range(levels)])
            self.final = nn.ModuleList(
                [MMLayer(d, m, m.final_window, m.final_group, shift=True) for _ in range(m.final_layers)]
            )

    # --- LiDAR to Image -------------------------------------------------------------------------------------------
    def lidar_to_image(self, vox, xyz, batch, img16, lidar2img, batch_size):
        """vox (N, C), xyz (N, 3), img16 (B*J, C, H, W), lidar2img (B, J, 4, 4) -> updated vox, img16."""
        bj, c, h16, w16 = img16.shape
        j = bj // batch_size
        h_img, w_img = h16 * self.stride, w16 * self.stride
        centres = cell_centres(xyz, self.cfg.voxel.point_range, self.cfg.encoder_grid)
        vi, vj, pu, pv = l2i_assign(centres, lidar2img[batch], (h_img, w_img), self.stride)
        # patch tokens: all patches of all cameras
        patches = img16.permute(0, 2, 3, 1).reshape(-1, c)  # (B*J*H*W, C)
        cam = torch.arange(bj, device=vox.device)
        vv, uu = torch.meshgrid(
            torch.arange(h16, device=vox.device), torch.arange(w16, device=vox.device), indexing="ij"
        )
        p_xyz = torch.stack(
            [(cam % j)[:, None, None] * w16 + uu, vv.expand(bj, -1, -1), torch.zeros_like(vv).expand(bj, -1, -1)], -1
        ).reshape(-1, 3)
        p_batch = (cam // j)[:, None].expand(-1, h16 * w16).reshape(-1)
        v_xyz = torch.stack([vj * w16 + pu, pv, torch.zeros_like(pu)], 1)
        feats = torch.cat([patches, vox[vi]])
        t_xyz = torch.cat([p_xyz, v_xyz])
        t_batch = torch.cat([p_batch, batch[vi]])
        grid = (j * w16, h16, 1)
        out = feats
        for layer in self.l2i_layers:
            out = layer(out, t_xyz, t_batch, batch_size, grid)
        n_p = len(patches)
        img16 = out[:n_p].view(bj, h16, w16, c).permute(0, 3, 1, 2)
        upd = out[n_p:] - vox[vi]
        count = vox.new_zeros(len(vox)).index_add(0, vi, vox.new_ones(len(vi))).clamp(min=1)
        vox = vox + vox.new_zeros(vox.shape).index_add(0, vi, upd) / count[:, None]
        return vox, img16

    # --- Image to LiDAR -------------------------------------------------------------------------------------------
    def image_tokens(self, xyz, batch, img16, lidar2img, batch_size):
        """Patch tokens with assigned 3D cells: (feats (P, C), xyz (P, 3), batch (P,), flat patch ids (P,))."""
        bj, c, h16, w16 = img16.shape
        j = bj // batch_size
        grid = self.cfg.encoder_grid
        cand, cand_b = with_neighbours(xyz, batch, grid)
        centres = cell_centres(cand, self.cfg.voxel.point_range, grid)
        uv, depth = project(centres, lidar2img[cand_b])
        m = self.cfg.mme
        patch, ci, offset = i2l_assign(uv, depth, cand_b, j, (h16, w16), self.stride, m.i2l_radius, m.i2l_candidates)
        maps = self.patch_conv(img16).permute(0, 2, 3, 1).reshape(-1, c)
        feats = maps[patch] + self.offset_embed(offset)
        return feats, cand[ci], cand_b[ci], patch

    def image_to_lidar(self, vox, xyz, batch, img16, lidar2img, batch_size):
        m = self.cfg.mme
        grid = self.cfg.encoder_grid
        vox, xyz, batch = diffuse(vox, xyz, batch, grid, m.diffusion_ratio)
        i_feats, i_xyz, i_batch, patch = self.image_tokens(xyz, batch, img16, lidar2img, batch_size)
        n_v = len(vox)
        f = torch.cat([vox, i_feats])
        c3 = torch.cat([xyz, i_xyz])
        b = torch.cat([batch, i_batch])
        skips = []
        g = grid
        for level, scale in enumerate(m.i2l_down_scales):
            f = self.down[level](f, c3, b, batch_size, g)
            c_low, b_low, inverse, g_low = merge_cells(c3, b, g, scale)
            skips.append((f, c3, b, g, inverse))
            f = self.merge[level](f, inverse, len(c_low))
            c3, b, g = c_low, b_low, g_low
        f = self.mid(f, c3, b, batch_size, g)
        for level in reversed(range(len(m.i2l_down_scales))):
            skip, c3, b, g, inverse = skips[level]
            f = self.expand[level](f, inverse, skip)
            f = self.up[level](f, c3, b, batch_size, g)
        for layer in self.final:
            f = layer(f, c3, b, batch_size, g)
        bj, c, h16, w16 = img16.shape
        flat = img16.permute(0, 2, 3, 1).reshape(-1, c)
        flat = flat.index_copy(0, patch, f[n_v:])
        img16 = flat.view(bj, h16, w16, c).permute(0, 3, 1, 2)
        return f[:n_v], xyz, batch, img16

    def forward(self, vox, coords, img16, lidar2img, batch_size):
        """vox (N, C), coords (N, 4) [b, z, y, x], img16 (B*J, C, H/16, W/16), lidar2img (B, J, 4, 4)
        -> vox (N', C), coords (N', 4) (N' >= N with diffusion), img16."""
        xyz = coords[:, [3, 2, 1]]
        batch = coords[:, 0]
        if self.cfg.mme.l2i:
            vox, img16 = self.lidar_to_image(vox, xyz, batch, img16, lidar2img, batch_size)
        if self.cfg.mme.i2l:
            vox, xyz, batch, img16 = self.image_to_lidar(vox, xyz, batch, img16, lidar2img, batch_size)
        coords = torch.stack([batch, xyz[:, 2], xyz[:, 1], xyz[:, 0]], 1)
        return vox, coords, img16
