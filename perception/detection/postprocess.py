"""NMS-free top-k decoding of the last decoder layer to ``Detections`` (optional circle NMS for the wheelchair node)."""

from __future__ import annotations

import numpy as np
import torch

from perception.core.types import Detections
from perception.detection.box_coder import decode_boxes
from perception.detection.config import PostConfig


def circle_nms(centres: np.ndarray, scores: np.ndarray, labels: np.ndarray, radius: float) -> np.ndarray:
    """Greedy per-class suppression of centres closer than ``radius`` m to a higher-scoring one. -> kept indices."""
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    for i in order:
        if all(labels[k] != labels[i] or np.hypot(*(centres[k] - centres[i])) >= radius for k in keep):
            keep.append(int(i))
    return np.asarray(keep, dtype=np.int64)


@torch.no_grad()
def decode_detections(
    logits: torch.Tensor,  # (Q, C) one sample, last layer
    code: torch.Tensor,  # (Q, 8)
    classes: tuple,  # ObjectClass per model class index
    cfg: PostConfig,
) -> Detections:
    scores = logits.sigmoid().flatten()  # (Q * C,)
    k = min(cfg.top_k, scores.numel())
    top, idx = scores.topk(k)
    q = idx // logits.shape[1]
    c = idx % logits.shape[1]
    keep = top >= cfg.score_threshold
    boxes = decode_boxes(code[q[keep]].double()).cpu().numpy()
    s = top[keep].double().cpu().numpy()
    lab = c[keep].cpu().numpy()
    if cfg.circle_nms_radius > 0 and len(s):
        kk = circle_nms(boxes[:, :2], s, lab, cfg.circle_nms_radius)
        boxes, s, lab = boxes[kk], s[kk], lab[kk]
    class_ids = np.asarray([int(classes[i]) for i in lab], dtype=np.int64)
    return Detections(boxes=boxes.reshape(-1, 7), scores=s, labels=class_ids)
