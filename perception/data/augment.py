"""Training augmentation of a (Frame, boxes) pair that keeps the LiDAR-camera geometry consistent.

Global 3D augmentation (seed facts: rotation +-pi/4, scale [0.9, 1.1], translation std 0.5 m, flips) moves points and
boxes by one 4x4 matrix ``A`` (``p' = A p``); every camera's ``lidar2cam`` becomes ``lidar2cam @ inv(A)``, so
``lidar2img' @ p' = lidar2img @ p``: a point projects onto the same pixel before and after. A flip makes ``A`` a
reflection; ``lidar2cam`` then stops being a rigid transform, which is what the projection needs (mmdetection3d's
BEVFusion pipeline does the same).

Image augmentation resizes by ``s`` and crops a window at ``(x0, y0)``: ``K' = M @ K`` with ``M`` mapping pixel
centres the way ``cv2.resize`` does (``u' = s (u + 0.5) - 0.5 - x0``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from perception.core.boxes import wrap_angle
from perception.core.types import CameraCalib, Frame


@dataclass(frozen=True)
class GlobalAugment:
    rotation: float = math.pi / 4  # rad, yaw drawn uniformly in [-rotation, rotation]
    scale: tuple[float, float] = (0.9, 1.1)  # uniform scale range
    translation_std: float = 0.5  # m, Gaussian translation per axis (x, y, z)
    flip_y_prob: float = 0.5  # probability of y -> -y (mirror left/right; keeps a forward field of view)
    flip_x_prob: float = 0.0  # probability of x -> -x (front/back; off: the wheelchair range is x >= 0)


@dataclass(frozen=True)
class ImageAugment:
    scale: tuple[float, float] = (0.9, 1.1)  # uniform resize factor range
    out_hw: tuple[int, int] | None = None  # (H, W) pixels of the crop; None: the input size


@dataclass(frozen=True)
class GridMask:
    """GridMask (Chen et al. 2020) as UniMT's released config uses it (p 0.7, ratio 0.5, mode 1, no rotation): with
    probability ``prob`` an image loses one square of side ``(1 - ratio) d`` in every ``d x d`` cell of a grid with a
    random period ``d`` in [2, min(H, W)) and a random offset. Dropped pixels take the normalisation mean, i.e. zero
    after normalisation, as in the original (which masks the normalised tensor)."""

    prob: float = 0.7
    ratio: float = 0.5  # kept fraction of each period along each axis
    fill_rgb: tuple[float, float, float] = (123.675, 116.28, 103.53)  # the image encoder's mean, RGB


@dataclass(frozen=True)
class GlobalTransform:
    """A drawn global transform: ``p' = matrix @ p``."""

    rotation: float  # rad
    scale: float
    translation: tuple[float, float, float]  # m
    flip_x: bool
    flip_y: bool

    @property
    def matrix(self) -> np.ndarray:
        F = np.diag([-1.0 if self.flip_x else 1.0, -1.0 if self.flip_y else 1.0, 1.0, 1.0])
        c, s = math.cos(self.rotation), math.sin(self.rotation)
        R = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
        A = np.diag([self.scale, self.scale, self.scale, 1.0]) @ R @ F
        A[:3, 3] = self.translation
        return A


def draw_global(cfg: GlobalAugment, rng: np.random.Generator) -> GlobalTransform:
    return GlobalTransform(
        rotation=float(rng.uniform(-cfg.rotation, cfg.rotation)),
        scale=float(rng.uniform(*cfg.scale)),
        translation=tuple(float(v) for v in rng.normal(0.0, cfg.translation_std, 3)),
        flip_x=bool(rng.random() < cfg.flip_x_prob),
        flip_y=bool(rng.random() < cfg.flip_y_prob),
    )


def transform_boxes_global(boxes: np.ndarray, t: GlobalTransform) -> np.ndarray:
    """(N, 7) boxes under the global transform: centres by the matrix, sizes scaled, yaw flipped then rotated."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    A = t.matrix
    out = b.copy()
    out[:, :3] = b[:, :3] @ A[:3, :3].T + A[:3, 3]
    out[:, 3:6] = b[:, 3:6] * t.scale
    yaw = b[:, 6]
    if t.flip_y:
        yaw = -yaw
    if t.flip_x:
        yaw = np.pi - yaw
    out[:, 6] = wrap_angle(yaw + t.rotation)
    return out


def apply_global(frame: Frame, boxes: np.ndarray, t: GlobalTransform) -> tuple[Frame, np.ndarray]:
    """Points, boxes and every camera's lidar2cam under ``t``; the ego pose is left as recorded (the ego frame is
    what moved, not the world). Returns a new Frame (inputs untouched) and the boxes."""
    A = t.matrix
    pts = np.asarray(frame.points, dtype=np.float32).copy()
    pts[:, :3] = (pts[:, :3].astype(np.float64) @ A[:3, :3].T + A[:3, 3]).astype(np.float32)
    inv = np.linalg.inv(A)
    cams = [replace(c, lidar2cam=np.asarray(c.lidar2cam) @ inv) for c in frame.cameras]
    return replace(frame, points=pts, cameras=cams), transform_boxes_global(boxes, t)


def resize_crop(
    image: np.ndarray, calib: CameraCalib, scale: float, x0: int, y0: int, out_hw: tuple[int, int]
) -> tuple[np.ndarray, CameraCalib]:
    """Resize ``image`` by ``scale``, crop ``out_hw`` at ``(x0, y0)`` (zero-padded where the window leaves the
    resized image); the calibration follows."""
    import cv2

    h, w = image.shape[:2]
    rw, rh = int(round(w * scale)), int(round(h * scale))
    # exact scale factors of the integer-sized resize
    sx, sy = rw / w, rh / h
    resized = cv2.resize(image, (rw, rh), interpolation=cv2.INTER_LINEAR)
    H, W = out_hw
    out = np.zeros((H, W, 3), dtype=image.dtype)
    xs, ys = max(x0, 0), max(y0, 0)
    xe, ye = min(x0 + W, rw), min(y0 + H, rh)
    if xe > xs and ye > ys:
        out[ys - y0 : ye - y0, xs - x0 : xe - x0] = resized[ys:ye, xs:xe]
    M = np.array([[sx, 0.0, 0.5 * sx - 0.5 - x0], [0.0, sy, 0.5 * sy - 0.5 - y0], [0.0, 0.0, 1.0]])
    return out, replace(calib, intrinsics=M @ np.asarray(calib.intrinsics), width=W, height=H)


def apply_image(frame: Frame, cfg: ImageAugment, rng: np.random.Generator) -> Frame:
    """Each camera: a scale drawn from ``cfg.scale`` and a random crop window of ``cfg.out_hw``."""
    images, cams = [], []
    for img, cam in zip(frame.images, frame.cameras, strict=True):
        s = float(rng.uniform(*cfg.scale))
        H, W = cfg.out_hw or img.shape[:2]
        rw, rh = int(round(img.shape[1] * s)), int(round(img.shape[0] * s))
        x0 = int(rng.integers(min(0, rw - W), max(0, rw - W) + 1))
        y0 = int(rng.integers(min(0, rh - H), max(0, rh - H) + 1))
        out, c = resize_crop(img, cam, s, x0, y0, (H, W))
        images.append(out)
        cams.append(c)
    return replace(frame, images=images, cameras=cams)


def grid_mask(image: np.ndarray, cfg: GridMask, rng: np.random.Generator) -> np.ndarray:
    """One image (H, W, 3) with the GridMask drawn from ``rng`` (a copy; the input is untouched)."""
    if rng.random() >= cfg.prob:
        return image
    h, w = image.shape[:2]
    d = int(rng.integers(2, max(min(h, w), 3)))
    side = max(int(round(d * (1.0 - cfg.ratio))), 1)
    oy, ox = int(rng.integers(0, d)), int(rng.integers(0, d))
    rows = ((np.arange(h) - oy) % d) < side  # (H,) inside a dropped band
    cols = ((np.arange(w) - ox) % d) < side  # (W,)
    out = image.copy()
    out[rows[:, None] & cols[None, :]] = np.round(cfg.fill_rgb).astype(image.dtype)
    return out


def apply_grid_mask(frame: Frame, cfg: GridMask, rng: np.random.Generator) -> Frame:
    """Every camera image of ``frame`` masked independently; calibration unchanged."""
    return replace(frame, images=[grid_mask(img, cfg, rng) for img in frame.images])


def project(points: np.ndarray, calib: CameraCalib) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) LiDAR points -> (N, 2) pixels and (N,) depth (m) through ``calib.lidar2img``."""
    p = np.c_[np.asarray(points, dtype=np.float64)[:, :3], np.ones(len(points))] @ calib.lidar2img.T
    return p[:, :2] / p[:, 2:3], p[:, 2]
