"""Torch Dataset of (augmented Frame, target boxes) for detector training, over any source of (Frame, Truth) pairs.

A source is anything with ``len()`` and ``src[i] -> (Frame, Truth)``: a ``perception.data.native.NativeSequence``,
``perception.data.kitti_source.KittiObjectFrames`` or a list. Items are augmented with a generator drawn from
``(seed, epoch, index)``, so an epoch is reproducible whatever the number of DataLoader workers. Batches keep Frames
(``perception.detection.inputs.frames_to_inputs`` turns them into model tensors).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from perception.core.classes import NUM_CLASSES
from perception.core.types import Frame, Truth
from perception.data.augment import GlobalAugment, ImageAugment, apply_global, apply_image, draw_global


@dataclass(frozen=True)
class DetectionDataConfig:
    min_points: int = 1  # LiDAR hits an object needs to be a target (objects no sensor sees cannot be detected)
    classes: tuple[int, ...] = tuple(range(NUM_CLASSES))  # ObjectClass values kept as targets
    global_aug: GlobalAugment | None = field(default_factory=GlobalAugment)  # None: no 3D augmentation
    image_aug: ImageAugment | None = None  # None: images as recorded
    with_images: bool = True  # False: LiDAR only (images are not decoded)


@dataclass
class DetectionSample:
    frame: Frame  # augmented; cameras carry the matching calibration
    boxes: np.ndarray  # (M, 7) targets in the (augmented) LiDAR frame
    labels: np.ndarray  # (M,) ObjectClass
    track_ids: np.ndarray  # (M,)


@dataclass
class DetectionBatch:
    frames: list[Frame]
    boxes: list[torch.Tensor]  # per sample (M_b, 7) float32
    labels: list[torch.Tensor]  # per sample (M_b,) int64

    def __len__(self) -> int:
        return len(self.frames)


def select_targets(truth: Truth, cfg: DetectionDataConfig) -> np.ndarray:
    """(N,) bool: objects that are detection targets (class kept, enough LiDAR points)."""
    return np.isin(truth.labels, cfg.classes) & (np.asarray(truth.num_points) >= cfg.min_points)


class DetectionDataset(torch.utils.data.Dataset):
    def __init__(self, sources: Sequence, cfg: DetectionDataConfig | None = None, seed: int = 0):
        self.sources = list(sources)
        self.cfg = cfg or DetectionDataConfig()
        self.seed = int(seed)
        self.epoch = 0
        self.index = [(s, i) for s, src in enumerate(self.sources) for i in range(len(src))]  # (source, frame)

    def set_epoch(self, epoch: int) -> None:
        """Draw different augmentations each epoch (call before iterating)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.index)

    def _load(self, s: int, i: int) -> tuple[Frame, Truth]:
        src = self.sources[s]
        if not self.cfg.with_images and hasattr(src, "frame"):
            return src.frame(i, with_images=False), src.truth(i)
        return src[i]

    def __getitem__(self, k: int) -> DetectionSample:
        s, i = self.index[k]
        frame, truth = self._load(s, i)
        keep = select_targets(truth, self.cfg)
        boxes = np.asarray(truth.boxes, dtype=np.float64)[keep]
        rng = np.random.default_rng([self.seed, self.epoch, k])
        if self.cfg.global_aug is not None:
            frame, boxes = apply_global(frame, boxes, draw_global(self.cfg.global_aug, rng))
        if self.cfg.image_aug is not None and frame.images:
            frame = apply_image(frame, self.cfg.image_aug, rng)
        return DetectionSample(frame, boxes, np.asarray(truth.labels)[keep], np.asarray(truth.track_ids)[keep])


def frame_classes(dataset: DetectionDataset) -> list[np.ndarray]:
    """Per item, the ObjectClass values of its targets (truth only: points and images are not read where the source
    has ``truth(i)``, as NativeSequence does)."""
    out = []
    for s, i in dataset.index:
        src = dataset.sources[s]
        truth = src.truth(i) if hasattr(src, "truth") else src[i][1]
        out.append(np.unique(np.asarray(truth.labels)[select_targets(truth, dataset.cfg)]))
    return out


def class_balanced_indices(
    classes_per_item: list[np.ndarray], rng: np.random.Generator, num_classes: int = NUM_CLASSES
) -> np.ndarray:
    """One epoch of CBGS-style class-balanced sampling (Zhu et al. 2019, used by UniMT's training).

    For each class c present in a fraction f_c of the item-class pairs, the items holding c are drawn (with
    replacement) ``round(n_c * (1 / C) / f_c)`` times, C being the number of classes present; the epoch is shuffled.
    Rare classes (cyclists here) are then seen about as often as common ones.
    """
    holders = [np.flatnonzero([c in cl for cl in classes_per_item]) for c in range(num_classes)]
    present = [h for h in holders if len(h)]
    if not present:
        return rng.permutation(len(classes_per_item))
    total = sum(len(h) for h in present)
    parts = []
    for h in present:
        frac = len(h) / total
        n = int(round(len(h) * (1.0 / len(present)) / frac))
        parts.append(rng.choice(h, size=n, replace=True))
    out = np.concatenate(parts)
    return out[rng.permutation(len(out))]


def collate_detection(samples: list[DetectionSample]) -> DetectionBatch:
    return DetectionBatch(
        frames=[s.frame for s in samples],
        boxes=[torch.as_tensor(s.boxes, dtype=torch.float32).reshape(-1, 7) for s in samples],
        labels=[torch.as_tensor(s.labels, dtype=torch.int64) for s in samples],
    )
