"""UniMT, the LiDAR-camera detector, as a composition of stages (each callable on its own for benchmarks).

points -> voxelise -> HardVFE -> sparse encoder ----\
images -> ConvNeXtV2 + FPN (strides 8/16/32) -------+-> MME (L2I, I2L) -> BEV (SECOND + FPN) -> decoder (MDA) -> heads
"""

from __future__ import annotations

import torch
from torch import nn

from perception.detection.bev_backbone import BEVBackbone, tokens_to_bev
from perception.detection.config import UniMTConfig
from perception.detection.decoder import Decoder
from perception.detection.image_encoder import ImageEncoder
from perception.detection.inputs import ModelInputs
from perception.detection.mme import MultiModalMambaEncoder
from perception.detection.sparse_encoder import SparseEncoder
from perception.detection.vfe import HardVFE
from perception.detection.voxelize import voxelize_batch


class UniMT(nn.Module):
    def __init__(self, cfg: UniMTConfig):
        super().__init__()
        self.cfg = cfg.validate()
        self.vfe = HardVFE(cfg.voxel)
        self.sparse = SparseEncoder(self.vfe.out_channels, cfg.voxel.grid_size, cfg.sparse)
        self.image = ImageEncoder(cfg.image) if cfg.use_camera else None
        self.mme = MultiModalMambaEncoder(cfg) if cfg.fusion_enabled else None
        self.bev = BEVBackbone(self.sparse.out_channels * cfg.bev.z_cells, cfg.bev)
        self.decoder = Decoder(cfg, self.bev.out_channels)

    # --- stages ---------------------------------------------------------------------------------------------------
    def voxel_features(self, inputs: ModelInputs) -> tuple[torch.Tensor, torch.Tensor]:
        v = self.cfg.voxel
        voxels, coords, counts = voxelize_batch(
            inputs.points, v, v.max_voxels_train if self.training else v.max_voxels_test
        )
        return self.vfe(voxels, counts, coords), coords  # (V, C), (V, 4) b z y x

    def sparse_features(self, feats, coords, batch_size: int):
        f, c, _ = self.sparse(feats, coords, batch_size)
        return f, c

    def image_features(self, inputs: ModelInputs) -> list[torch.Tensor]:
        if self.image is None:
            return []
        return self.image(inputs.images)  # 3 x (B*J, d, H/s, W/s)

    def fuse(self, vox, coords, images, lidar2img, batch_size: int):
        if self.mme is None:
            return vox, coords, images
        vox, coords, img16 = self.mme(vox, coords, images[1], lidar2img, batch_size)
        return vox, coords, [images[0], img16, images[2]]

    def bev_features(self, vox, coords, batch_size: int) -> torch.Tensor:
        dense = tokens_to_bev(vox, coords, batch_size, self.cfg.encoder_grid, self.cfg.bev.z_cells)
        return self.bev(dense)  # (B, Cb, Y, X)

    def forward(self, inputs: ModelInputs, extra_ref=None, attn_mask=None):
        """-> per decoder layer (logits (B, T, C), box code (B, T, 8))."""
        b = inputs.batch_size
        vox, coords = self.voxel_features(inputs)
        vox, coords = self.sparse_features(vox, coords, b)
        images = self.image_features(inputs)
        vox, coords, images = self.fuse(vox, coords, images, inputs.lidar2img, b)
        bev = self.bev_features(vox, coords, b)
        return self.decoder(bev, images, inputs.lidar2img, extra_ref, attn_mask)


def build_unimt(cfg: UniMTConfig, seed: int = 0) -> UniMT:
    """Construct with parameters initialised from ``seed`` (the global RNG state is left as it was)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return UniMT(cfg)
