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
from perception.data.augment import (
    GlobalAugment,
    GridMask,
    ImageAugment,
    apply_global,
    apply_grid_mask,
    apply_image,
    draw_global,
)


@dataclass(frozen=True)
class DetectionDataConfig:
    """Which objects are targets, and the training augmentations.

    Observability rule: an object of a kept class is a *target* when it has at least ``min_points`` LiDAR hits or a
    camera-visible fraction of at least ``min_visible``. Objects of a kept class that fail the rule are *ignored*:
    neither targets nor negatives (a query that lands on one is not punished; see ``Detector.forward_train``).
    """

    min_points: int = 3  # LiDAR hits that make an object observable
    min_visible: float = 0.3  # camera visibility fraction in [0, 1] that makes it observable (> 1: LiDAR only)
    classes: tuple[int, ...] = tuple(range(NUM_CLASSES))  # ObjectClass values kept as targets
    global_aug: GlobalAugment | None = field(default_factory=GlobalAugment)  # None: no 3D augmentation
    image_aug: ImageAugment | None = None  # None: images as recorded
    grid_mask: GridMask | None = None  # None: no GridMask on the images
    with_images: bool = True  # False: LiDAR only (images are not decoded)


@dataclass
class DetectionSample:
    frame: Frame  # augmented; cameras carry the matching calibration
    boxes: np.ndarray  # (M, 7) targets in the (augmented) LiDAR frame
    labels: np.ndarray  # (M,) ObjectClass
    track_ids: np.ndarray  # (M,)
    ignore_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))  # (K, 7) unobservable, kept classes


@dataclass
class DetectionBatch:
    """What ``Detector.forward_train`` consumes: frames, their targets and their ignored objects."""

    frames: list[Frame]
    boxes: list[torch.Tensor]  # per sample (M_b, 7) float32, LiDAR frame
    labels: list[torch.Tensor]  # per sample (M_b,) int64 ObjectClass
    ignore: list[torch.Tensor] | None = None  # per sample (K_b, 7) float32: neither targets nor negatives

    def __len__(self) -> int:
        return len(self.frames)

    @staticmethod
    def from_truths(frames: list[Frame], truths: list[Truth], cfg: DetectionDataConfig | None = None):
        """Targets and ignored objects of un-augmented frames by the observability rule of ``cfg``."""
        if len(frames) != len(truths):
            raise ValueError(f"DetectionBatch: {len(frames)} frames but {len(truths)} truths")
        cfg = cfg or DetectionDataConfig()
        boxes, labels, ignore = [], [], []
        for t in truths:
            keep, ign = select_targets(t, cfg), select_ignored(t, cfg)
            b = np.asarray(t.boxes, dtype=np.float32).reshape(-1, 7)
            boxes.append(torch.as_tensor(b[keep]))
            labels.append(torch.as_tensor(np.asarray(t.labels, dtype=np.int64)[keep]))
            ignore.append(torch.as_tensor(b[ign]))
        return DetectionBatch(list(frames), boxes, labels, ignore)


def observable(truth: Truth, cfg: DetectionDataConfig) -> np.ndarray:
    """(N,) bool: at least ``min_points`` LiDAR hits or a camera-visible fraction of at least ``min_visible``.

    Truth without either field (human-annotated real data such as KITTI labels, where every labelled object was
    seen by the annotator) is observable throughout."""
    n = len(truth.boxes)
    pts = np.asarray(truth.num_points).reshape(-1)
    vis = np.asarray(truth.visible, dtype=np.float64).reshape(-1)
    for name, a in (("num_points", pts), ("visible", vis)):
        if len(a) not in (0, n):
            raise ValueError(f"Truth.{name}: {len(a)} entries for {n} boxes")
    if len(pts) == 0 and len(vis) == 0:
        return np.ones(n, dtype=bool)
    seen = pts >= cfg.min_points if len(pts) else np.zeros(n, dtype=bool)
    if len(vis):
        seen |= vis >= cfg.min_visible
    return seen


def select_targets(truth: Truth, cfg: DetectionDataConfig) -> np.ndarray:
    """(N,) bool: objects that are detection targets (class kept, observable)."""
    return np.isin(truth.labels, cfg.classes) & observable(truth, cfg)


def select_ignored(truth: Truth, cfg: DetectionDataConfig) -> np.ndarray:
    """(N,) bool: objects of a kept class that no sensor observes well enough: neither targets nor negatives."""
    return np.isin(truth.labels, cfg.classes) & ~observable(truth, cfg)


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

    def truth(self, k: int) -> Truth:
        """Un-augmented truth of item ``k``; points and images are not read where the source has ``truth(i)``."""
        s, i = self.index[k]
        src = self.sources[s]
        return src.truth(i) if hasattr(src, "truth") else src[i][1]

    def _load(self, s: int, i: int) -> tuple[Frame, Truth]:
        src = self.sources[s]
        if not self.cfg.with_images and hasattr(src, "frame"):
            return src.frame(i, with_images=False), src.truth(i)
        return src[i]

    def __getitem__(self, k: int) -> DetectionSample:
        s, i = self.index[k]
        frame, truth = self._load(s, i)
        keep, ign = select_targets(truth, self.cfg), select_ignored(truth, self.cfg)
        all_boxes = np.asarray(truth.boxes, dtype=np.float64).reshape(-1, 7)
        rng = np.random.default_rng([self.seed, self.epoch, k])
        if self.cfg.global_aug is not None:
            frame, all_boxes = apply_global(frame, all_boxes, draw_global(self.cfg.global_aug, rng))
        if self.cfg.image_aug is not None and frame.images:
            frame = apply_image(frame, self.cfg.image_aug, rng)
        if self.cfg.grid_mask is not None and frame.images:
            frame = apply_grid_mask(frame, self.cfg.grid_mask, rng)
        return DetectionSample(
            frame,
            all_boxes[keep],
            np.asarray(truth.labels)[keep],
            np.asarray(truth.track_ids)[keep],
            all_boxes[ign],
        )


def frame_classes(dataset: DetectionDataset) -> list[np.ndarray]:
    """Per item, the ObjectClass values of its targets (truth only: points and images are not read where the source
    has ``truth(i)``, as NativeSequence does)."""
    out = []
    for k in range(len(dataset)):
        truth = dataset.truth(k)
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
        ignore=[torch.as_tensor(s.ignore_boxes, dtype=torch.float32).reshape(-1, 7) for s in samples],
    )
