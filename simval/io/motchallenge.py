"""Reader for MOTChallenge 2D tracking files (``frame, id, x, y, w, h, conf, ...`` comma separated)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class MotChallengeTracks:
    frame: np.ndarray  # (N,) int
    track_id: np.ndarray  # (N,) int
    xywh: np.ndarray  # (N, 4) left, top, width, height in pixels
    confidence: np.ndarray  # (N,)

    @property
    def xyxy(self) -> np.ndarray:
        """(N, 4) [x1, y1, x2, y2]."""
        return np.c_[self.xywh[:, :2], self.xywh[:, :2] + self.xywh[:, 2:]]


def read_motchallenge(path: Path | str, min_confidence: float = -1.0) -> MotChallengeTracks:
    """Rows with ``confidence >= min_confidence`` (MOTChallenge marks ignored truth with 0)."""
    path = Path(path)
    rows = []
    for line_no, raw in enumerate(path.read_text().splitlines(), start=1):
        if not raw.strip():
            continue
        fields = raw.replace(" ", "").split(",")
        if len(fields) < 7:
            raise ValueError(f"{path}:{line_no}: expected at least 7 comma-separated columns, got {len(fields)}")
        try:
            vals = [float(v) for v in fields[:7]]
        except ValueError:
            raise ValueError(f"{path}:{line_no}: non-numeric value in {raw!r}") from None
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"{path}:{line_no}: non-finite value in {raw!r}")
        if vals[4] <= 0 or vals[5] <= 0:
            raise ValueError(f"{path}:{line_no}: non-positive box size (w, h) = ({vals[4]}, {vals[5]})")
        rows.append(vals)
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 7)
    a = a[a[:, 6] >= min_confidence]
    return MotChallengeTracks(a[:, 0].astype(np.int64), a[:, 1].astype(np.int64), a[:, 2:6].copy(), a[:, 6].copy())
