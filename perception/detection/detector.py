"""The detector API: ``Detector(cfg)(frame) -> Detections`` and ``forward_train(batch) -> losses``."""

from __future__ import annotations

import torch

from perception.core.types import Detections, Frame
from perception.data.detection import DetectionBatch
from perception.detection.box_coder import encode_boxes
from perception.detection.config import PostConfig, UniMTConfig, wheelchair
from perception.detection.denoising import make_denoising_queries
from perception.detection.inputs import frames_to_inputs
from perception.detection.losses import detection_losses
from perception.detection.matching import hungarian_match
from perception.detection.postprocess import decode_detections
from perception.detection.unimt import UniMT, build_unimt

# Training batches: frames, targets and ignored (unobservable) objects; ``TrainBatch.from_truths(frames, truths)``
# applies the observability rule of ``perception.data.detection.DetectionDataConfig`` to un-augmented truth.
TrainBatch = DetectionBatch

IGNORE_MARGIN = 0.3  # m: a query whose centre is within an ignored box's half-diagonal + this is not a negative


def on_ignored(code: torch.Tensor, ignore: torch.Tensor, margin: float = IGNORE_MARGIN) -> torch.Tensor:
    """(Q, 8) box codes, (K, 7) ignored boxes -> (Q,) bool: the query's BEV centre is within an ignored box's
    half-diagonal + ``margin`` of its centre."""
    if len(ignore) == 0:
        return torch.zeros(len(code), dtype=torch.bool, device=code.device)
    reach = 0.5 * torch.hypot(ignore[:, 3], ignore[:, 4]) + margin  # (K,)
    d = torch.cdist(code[:, :2], ignore[:, :2])  # (Q, K)
    return (d <= reach[None]).any(1)


class Detector:
    def __init__(self, cfg: UniMTConfig | None = None, model: UniMT | None = None, seed: int = 0, device="cpu"):
        self.cfg = (cfg or wheelchair()).validate()
        self.device = torch.device(device)
        self.model = (model or build_unimt(self.cfg, seed)).to(self.device)

    @torch.no_grad()
    def detect(self, frames: list[Frame], post: PostConfig | None = None) -> list[Detections]:
        """Detections per frame; ``post`` overrides the config's decoding (top-k, score threshold, NMS)."""
        self.model.eval()
        inputs = frames_to_inputs(frames, self.cfg, self.device)
        logits, code = self.model(inputs)[-1]
        post = post or self.cfg.post
        return [decode_detections(logits[i], code[i], self.cfg.classes, post) for i in range(len(frames))]

    def __call__(self, frame: Frame) -> Detections:
        return self.detect([frame])[0]

    def _targets(self, batch: DetectionBatch):
        """Targets of the model's classes with centres inside the range -> per-sample (boxes, class indices); the
        ignored boxes of every sample (the model's classes only)."""
        r = self.cfg.voxel.point_range
        boxes, labels, ignore = [], [], []
        for k, (b, obj) in enumerate(zip(batch.boxes, batch.labels, strict=True)):
            b = torch.as_tensor(b, dtype=torch.float32, device=self.device).reshape(-1, 7)
            lab = [self.cfg.classes.index(c) if c in self.cfg.classes else -1 for c in torch.as_tensor(obj).tolist()]
            lab = torch.as_tensor(lab, dtype=torch.long, device=self.device)
            inside = (lab >= 0) & (b[:, 0] >= r[0]) & (b[:, 0] < r[3]) & (b[:, 1] >= r[1]) & (b[:, 1] < r[4])
            boxes.append(b[inside])
            labels.append(lab[inside])
            ign = batch.ignore[k] if batch.ignore is not None else torch.zeros(0, 7)
            ignore.append(torch.as_tensor(ign, dtype=torch.float32, device=self.device).reshape(-1, 7))
        return boxes, labels, ignore

    def forward_train(
        self, batch: DetectionBatch, generator: torch.Generator | None = None, denoising: bool = True
    ) -> dict[str, torch.Tensor]:
        """Losses of every decoder layer (matched queries and denoising queries). ``loss`` is their sum.

        Queries left unmatched whose centre lies on an ignored (unobservable) object are neither positives nor
        negatives. ``denoising=False`` drops the denoising queries (the last part of training, as in the original).
        """
        if not (len(batch.frames) == len(batch.boxes) == len(batch.labels)):
            raise ValueError(
                f"TrainBatch: {len(batch.frames)} frames, {len(batch.boxes)} box sets, {len(batch.labels)} label sets"
            )
        self.model.train()
        cfg = self.cfg
        inputs = frames_to_inputs(batch.frames, cfg, self.device)
        gt_boxes, gt_labels, ignore = self._targets(batch)
        gt_code = [encode_boxes(b) for b in gt_boxes]
        dc = cfg.decoder
        dn = make_denoising_queries(
            gt_boxes,
            gt_labels,
            gt_code,
            dc.dn_groups if denoising else 0,
            dc.dn_noise,
            dc.dn_split,
            dc.num_queries,
            cfg.num_classes,
            cfg.voxel.point_range,
            generator,
        )
        mask = None if dn is None else dn.attn_mask.repeat_interleave(dc.num_heads, 0)
        outs = self.model(inputs, None if dn is None else dn.ref, mask)
        n_dn = 0 if dn is None else dn.count
        num_pos = float(max(sum(len(g) for g in gt_labels), 1))
        losses: dict[str, torch.Tensor] = {}
        for layer, (logits, code) in enumerate(outs):
            q_logits, q_code = logits[:, n_dn:], code[:, n_dn:]
            labels = torch.full(q_logits.shape[:2], cfg.num_classes, dtype=torch.long, device=self.device)
            targets = torch.zeros_like(q_code)
            for i in range(len(gt_boxes)):
                qi, gi = hungarian_match(q_logits[i], q_code[i], gt_labels[i], gt_code[i], cfg.loss)
                if len(ignore[i]):
                    labels[i, on_ignored(q_code[i].detach(), ignore[i])] = -1
                labels[i, qi] = gt_labels[i][gi]
                targets[i, qi] = gt_code[i][gi]
            cls, l1 = detection_losses(
                q_logits.flatten(0, 1), q_code.flatten(0, 1), labels.flatten(), targets.flatten(0, 1), num_pos, cfg.loss
            )
            losses[f"layer{layer}.cls"], losses[f"layer{layer}.l1"] = cls, l1
            if dn is not None:
                n_valid = float(max((dn.labels >= 0).sum().item() / max(dc.dn_groups, 1), 1))
                cls, l1 = detection_losses(
                    logits[:, :n_dn].flatten(0, 1),
                    code[:, :n_dn].flatten(0, 1),
                    dn.labels.flatten(),
                    dn.target_code.flatten(0, 1),
                    n_valid * dc.dn_groups,
                    cfg.loss,
                )
                losses[f"layer{layer}.dn_cls"], losses[f"layer{layer}.dn_l1"] = cls, l1
        losses["loss"] = sum(losses.values())
        return losses
