"""UniMT configurations: frozen dataclasses with units, factory functions per setting, ablation switches.

Sizes follow the released configs (``../shared/reference/seed_code_facts.md``). Deviations, stated once:

- Wheelchair range: the released [0, 14.4] x [-9.6, 9.6] m (the paper states [0, 15] x [-10, 10]); it divides evenly
  into 0.075 m voxels and into the 8x BEV stride. The grid is derived from range and voxel size (the released sparse
  shape was transposed).
- Serialisation Eq. (2) uses the number of windows per axis instead of the window size (see ``serialization.py``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from enum import Enum

from perception.core.classes import ObjectClass


class Fusion(Enum):
    """How decoder queries read the BEV and image features (paper, MDA ablation table)."""

    MDA = "mda"  # 3D multi-modal deformable attention (ours)
    GLOBAL = "global"  # global cross-attention to all BEV and image tokens (CMT-like)
    BILINEAR = "bilinear"  # bilinear sampling at the reference point, concatenation and an MLP


@dataclass(frozen=True)
class VoxelConfig:
    point_range: tuple[float, float, float, float, float, float] = (
        0.0,
        -9.6,
        -1.4,
        14.4,
        9.6,
        4.0,
    )  # m, x0 y0 z0 x1 y1 z1
    voxel_size: tuple[float, float, float] = (0.075, 0.075, 0.15)  # m
    max_points_per_voxel: int = 20
    max_voxels_train: int = 120_000
    max_voxels_test: int = 160_000
    point_features: int = 4  # x, y, z, intensity (the time offset is not used)

    @property
    def grid_size(self) -> tuple[int, int, int]:
        """(nx, ny, nz) voxels, derived from the range and the voxel size."""
        r, v = self.point_range, self.voxel_size
        return tuple(int(round((r[i + 3] - r[i]) / v[i])) for i in range(3))

    def validate(self) -> None:
        r, v = self.point_range, self.voxel_size
        for i, axis in enumerate("xyz"):
            if not r[i + 3] > r[i]:
                raise ValueError(f"VoxelConfig.point_range: {axis}1={r[i + 3]} must exceed {axis}0={r[i]}")
            if v[i] <= 0:
                raise ValueError(f"VoxelConfig.voxel_size[{i}] must be positive, got {v[i]}")
            n = (r[i + 3] - r[i]) / v[i]
            if abs(n - round(n)) > 1e-6:
                raise ValueError(f"VoxelConfig: {axis} range {r[i + 3] - r[i]} m is not a multiple of voxel {v[i]} m")


@dataclass(frozen=True)
class SparseEncoderConfig:
    channels: tuple[int, int, int, int] = (16, 32, 64, 128)  # input/stage1, stage2, stage3, output
    blocks_per_stage: int = 2  # SparseBasicBlocks per stage


@dataclass(frozen=True)
class BEVConfig:
    z_cells: int = 2  # encoder z cells are pooled to this many before flattening: C * z_cells BEV channels
    second_channels: tuple[int, ...] = (128, 128, 256)
    second_layers: tuple[int, ...] = (1, 2, 2)
    second_strides: tuple[int, ...] = (1, 2, 2)
    fpn_channels: tuple[int, ...] = (128, 128, 128)
    fpn_upsample: tuple[float, ...] = (0.5, 1.0, 2.0)

    @property
    def out_channels(self) -> int:
        return sum(self.fpn_channels)

    @property
    def stride(self) -> int:
        """BEV output stride relative to the sparse-encoder output grid."""
        return int(round(self.second_strides[0] / self.fpn_upsample[0]))


@dataclass(frozen=True)
class ImageConfig:
    num_cameras: int = 1
    image_hw: tuple[int, int] = (480, 640)  # pixels; frames are resized to this (intrinsics scaled)
    depths: tuple[int, int, int, int] = (2, 2, 8, 2)  # ConvNeXtV2-nano
    dims: tuple[int, int, int, int] = (80, 160, 320, 640)
    fpn_channels: int = 128
    drop_path: float = 0.1
    mean_bgr: tuple[float, float, float] = (103.53, 116.28, 123.675)
    std_bgr: tuple[float, float, float] = (57.375, 57.12, 58.395)


@dataclass(frozen=True)
class MMEConfig:
    l2i: bool = True  # LiDAR-to-Image branch (disabled in the released code; the paper's full model has it)
    i2l: bool = True  # Image-to-LiDAR branch
    d_state: int = 16
    d_conv: int = 4
    expand: int = 2
    dt_rank: int = 8
    drop_path: float = 0.2
    i2l_radius: float = 1.0  # patches (stride-16 cells); candidates farther from a patch centre are ignored, <= 1
    i2l_candidates: int = 3  # nearest projected candidates per patch; the front-most of them is chosen
    i2l_window: tuple[int, int, int] = (13, 13, 4)  # (Wx, Wy, Wz) encoder cells
    i2l_group: int = 512
    i2l_down_scales: tuple[tuple[int, int, int], ...] = ((2, 2, 2), (2, 2, 2))  # (sx, sy, sz) per down level
    final_window: tuple[int, int, int] = (13, 13, 2)
    final_group: int = 256
    final_layers: int = 1  # shifted MM-layers after the LION-style block
    l2i_window: tuple[int, int, int] = (13, 13, 1)  # (Wu, Wv, 1) patches
    l2i_group: int = 1024
    l2i_layers: int = 1
    diffusion_ratio: float = 0.2  # fraction of voxels (by activation) spawning empty neighbours; 0 disables


@dataclass(frozen=True)
class DecoderConfig:
    num_layers: int = 6
    d_model: int = 128
    num_heads: int = 8
    ffn_dim: int = 512
    dropout: float = 0.1
    num_queries: int = 150
    num_points: int = 13  # MDA sampling points per query (the released code; the paper text says 8)
    offset_init: float = 2.0  # m, sampling offsets initialised U(-offset_init, offset_init)
    fusion: Fusion = Fusion.MDA
    multi_scale: bool = True  # image levels 8/16/32 in the decoder; False: only the fused stride-16 map
    dn_groups: int = 10  # denoising groups in training; 0 disables
    dn_noise: float = 1.0  # centre noise U(-1, 1) * size / 2 * dn_noise
    dn_split: float = 0.75  # noise norm above which a denoising query's target is background
    # Deviation (a convergence aid, off by default as in the released code): each layer samples around the box
    # centre the previous layer predicted (Deformable DETR's iterative refinement, detached), instead of every layer
    # sampling around the same learned reference point. No parameter changes.
    refine_references: bool = False


@dataclass(frozen=True)
class LossConfig:
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0
    cls_weight: float = 2.0
    l1_weight: float = 0.25
    code_weights: tuple[float, ...] = (2.0, 2.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)  # x y z log-l w h sin cos
    cost_cls: float = 2.0
    cost_l1: float = 0.25
    # Heading regression (sin, cos) compared with the target and with the target turned by a half turn, the smaller
    # taken, in the loss and in the matching cost. A box is the same box under yaw + pi, and a pedestrian or cyclist
    # seen by 16 beams rarely shows which way it faces: against the one-sided target the (sin, cos) output is pulled
    # to the average of both answers, near zero, and its decoded yaw is noise (mean |sin|, |cos| errors of 0.5-0.9
    # measured on pedestrians and cyclists). The tracker corrects a flipped yaw (SimpleTrack's pi correction).
    # False: the released loss.
    heading_half_turn: bool = False


@dataclass(frozen=True)
class PostConfig:
    top_k: int = 50
    score_threshold: float = 0.1
    circle_nms_radius: float = 0.0  # m; 0 = NMS-free (the paper); the released wheelchair node used 0.55


@dataclass(frozen=True)
class UniMTConfig:
    name: str = "wheelchair"
    classes: tuple[ObjectClass, ...] = (ObjectClass.PEDESTRIAN, ObjectClass.CAR, ObjectClass.CYCLIST)
    use_camera: bool = True  # False: LiDAR-only ablation (no image branch, no MME, BEV-only decoder)
    voxel: VoxelConfig = field(default_factory=VoxelConfig)
    sparse: SparseEncoderConfig = field(default_factory=SparseEncoderConfig)
    bev: BEVConfig = field(default_factory=BEVConfig)
    image: ImageConfig = field(default_factory=ImageConfig)
    mme: MMEConfig = field(default_factory=MMEConfig)
    decoder: DecoderConfig = field(default_factory=DecoderConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    post: PostConfig = field(default_factory=PostConfig)

    @property
    def num_classes(self) -> int:
        return len(self.classes)

    @property
    def encoder_grid(self) -> tuple[int, int, int]:
        """(nx, ny, nz) of the sparse-encoder output (two stride-2 convs; z has no padding)."""
        nx, ny, nz = self.voxel.grid_size
        for _ in range(2):
            nx, ny, nz = (nx + 2 - 3) // 2 + 1, (ny + 2 - 3) // 2 + 1, (nz - 3) // 2 + 1
        return nx, ny, nz

    @property
    def bev_grid(self) -> tuple[int, int]:
        """(nx, ny) cells of the BEV feature map."""
        nx, ny, _ = self.encoder_grid
        return nx // self.bev.stride, ny // self.bev.stride

    @property
    def fusion_enabled(self) -> bool:
        return self.use_camera and (self.mme.l2i or self.mme.i2l)

    def validate(self) -> UniMTConfig:
        self.voxel.validate()
        nx, ny, nz = self.encoder_grid
        if nz < self.bev.z_cells:
            raise ValueError(f"{self.name}: encoder z cells {nz} fewer than BEV z_cells {self.bev.z_cells}")
        s = math.prod(self.bev.second_strides)
        if nx % s or ny % s:
            raise ValueError(f"{self.name}: encoder grid {(nx, ny)} not divisible by the SECOND strides' product {s}")
        h, w = self.image.image_hw
        if h % 32 or w % 32:
            raise ValueError(f"{self.name}: image_hw {self.image.image_hw} must be multiples of 32")
        if not 0 < self.mme.i2l_radius <= 1.0:
            raise ValueError(f"{self.name}: mme.i2l_radius {self.mme.i2l_radius} must be in (0, 1] patches")
        if self.decoder.d_model % self.decoder.num_heads:
            raise ValueError(f"{self.name}: d_model {self.decoder.d_model} not divisible by heads")
        if self.use_camera and self.image.fpn_channels != self.decoder.d_model:
            raise ValueError(f"{self.name}: image fpn_channels must equal decoder d_model")
        if self.sparse.channels[-1] != self.decoder.d_model and self.fusion_enabled:
            raise ValueError(f"{self.name}: sparse output channels must equal d_model for the MME")
        return self


def wheelchair() -> UniMTConfig:
    """The paper's wheelchair robot: 1 camera 480x640, 16-beam LiDAR, Pedestrian/Cyclist (Car kept for CODa weights)."""
    return UniMTConfig(post=PostConfig(top_k=50, score_threshold=0.1, circle_nms_radius=0.55)).validate()


def wheelchair_cpu() -> UniMTConfig:
    """Wheelchair setting sized for real time on a 2-core CPU (measured by ``simval bench detector``).

    Both MME branches and every stage are kept; sizes are cut where the CPU time went: 0.15 x 0.15 x 0.2 m voxels,
    one SparseBasicBlock per stage, a 192x256 image with a ConvNeXtV2-atto-like backbone, Mamba expand 1 with one
    MM-Layer per branch (no down level), a narrower SECOND, 3 decoder layers with 100 queries and 8 points.
    """
    return UniMTConfig(
        name="wheelchair_cpu",
        voxel=VoxelConfig(voxel_size=(0.15, 0.15, 0.2), max_points_per_voxel=10, max_voxels_test=40_000),
        sparse=SparseEncoderConfig(channels=(16, 32, 64, 128), blocks_per_stage=1),
        bev=BEVConfig(second_channels=(64, 64, 128), second_layers=(1, 1, 1), fpn_channels=(64, 64, 64)),
        image=ImageConfig(image_hw=(192, 256), depths=(2, 2, 2, 2), dims=(32, 64, 128, 256), drop_path=0.0),
        mme=MMEConfig(
            expand=1,
            i2l_window=(13, 13, 4),
            i2l_group=256,
            i2l_down_scales=(),
            final_layers=0,
            l2i_group=256,
            drop_path=0.1,
        ),
        decoder=DecoderConfig(num_layers=3, num_queries=100, num_points=8, ffn_dim=256),
        loss=LossConfig(heading_half_turn=True),
        post=PostConfig(top_k=50, score_threshold=0.1, circle_nms_radius=0.55),
    ).validate()


def coda() -> UniMTConfig:
    """CODa: 2 cameras 640x768, range [-21, 21]^2 x [-1.8, 5.4] m, 500 queries, top-100."""
    return UniMTConfig(
        name="coda",
        voxel=VoxelConfig(point_range=(-21.0, -21.0, -1.8, 21.0, 21.0, 5.4), voxel_size=(0.075, 0.075, 0.2)),
        image=ImageConfig(num_cameras=2, image_hw=(640, 768)),
        decoder=DecoderConfig(num_queries=500),
        post=PostConfig(top_k=100, score_threshold=0.1),
    ).validate()


def nuscenes() -> UniMTConfig:
    """nuScenes: 6 cameras (256x704), range [-54, 54]^2 x [-5, 3] m, ConvNeXtV2-tiny, 900 queries."""
    return UniMTConfig(
        name="nuscenes",
        voxel=VoxelConfig(
            point_range=(-54.0, -54.0, -5.0, 54.0, 54.0, 3.0), voxel_size=(0.075, 0.075, 0.2), point_features=4
        ),
        image=ImageConfig(num_cameras=6, image_hw=(256, 704), depths=(3, 3, 9, 3), dims=(96, 192, 384, 768)),
        decoder=DecoderConfig(num_queries=900),
        post=PostConfig(top_k=300, score_threshold=0.0),
    ).validate()


def tiny(num_cameras: int = 1) -> UniMTConfig:
    """Test-sized model: small grid, image 64x96, narrow layers; every component present."""
    return UniMTConfig(
        name="tiny",
        voxel=VoxelConfig(
            point_range=(0.0, -4.8, -1.0, 9.6, 4.8, 2.0),
            voxel_size=(0.15, 0.15, 0.2),
            max_points_per_voxel=8,
            max_voxels_train=8000,
            max_voxels_test=8000,
        ),
        sparse=SparseEncoderConfig(channels=(8, 16, 32, 32), blocks_per_stage=1),
        bev=BEVConfig(second_channels=(32, 32, 64), second_layers=(1, 1, 1), fpn_channels=(32, 32, 32)),
        image=ImageConfig(
            num_cameras=num_cameras,
            image_hw=(64, 96),
            depths=(1, 1, 1, 1),
            dims=(8, 16, 32, 64),
            fpn_channels=32,
            drop_path=0.0,
        ),
        mme=MMEConfig(
            d_state=4,
            dt_rank=4,
            i2l_window=(5, 5, 2),
            i2l_group=32,
            i2l_down_scales=((2, 2, 2),),
            final_window=(5, 5, 2),
            final_group=32,
            l2i_window=(3, 3, 1),
            l2i_group=16,
            drop_path=0.0,
        ),
        decoder=DecoderConfig(
            num_layers=2, d_model=32, num_heads=4, ffn_dim=64, dropout=0.0, num_queries=20, num_points=4, dn_groups=2
        ),
        post=PostConfig(top_k=10, score_threshold=0.0),
    ).validate()


def ablation(
    cfg: UniMTConfig,
    *,
    l2i: bool | None = None,
    i2l: bool | None = None,
    fusion: Fusion | None = None,
    multi_scale: bool | None = None,
    lidar_only: bool = False,
) -> UniMTConfig:
    """A variant of ``cfg`` for the paper's ablation tables (MME branches, decoder fusion, multi-scale, LiDAR-only)."""
    mme = dataclasses.replace(cfg.mme, **{k: v for k, v in (("l2i", l2i), ("i2l", i2l)) if v is not None})
    dec = dataclasses.replace(
        cfg.decoder, **{k: v for k, v in (("fusion", fusion), ("multi_scale", multi_scale)) if v is not None}
    )
    return dataclasses.replace(cfg, mme=mme, decoder=dec, use_camera=cfg.use_camera and not lidar_only).validate()


# Named settings for command lines (benchmarks, training scripts).
CONFIGS = {"wheelchair": wheelchair, "wheelchair_cpu": wheelchair_cpu, "coda": coda, "nuscenes": nuscenes, "tiny": tiny}
