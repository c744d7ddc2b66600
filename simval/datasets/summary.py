"""What a generated run holds: frames, bytes, objects per class, and RTMCT trajectory samples."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perception.core.classes import CLASS_NAMES, NUM_CLASSES
from perception.data.native import open_dataset


def summarize(root: Path | str, min_points: int = 5, rtmct_configs: tuple = ()) -> dict:
    """Counts over every completed sequence under ``root``; ``min_points``: LiDAR hits for an object to count as seen.

    ``rtmct_configs``: RTMCT configs to count trajectory samples for (e.g. ``perception.prediction.config.WHEELCHAIR``).
    """
    root = Path(root)
    seqs = open_dataset(root)
    objects = np.zeros(NUM_CLASSES, dtype=np.int64)
    seen = np.zeros(NUM_CLASSES, dtype=np.int64)
    frames = 0
    for seq in seqs:
        for truth in seq.truths():
            frames += 1
            for c in range(NUM_CLASSES):
                is_c = np.asarray(truth.labels) == c
                objects[c] += int(is_c.sum())
                seen[c] += int((is_c & (np.asarray(truth.num_points) >= min_points)).sum())
    size = sum(f.stat().st_size for f in root.rglob("*") if f.is_file())
    out = {
        "sequences": len(seqs),
        "frames": frames,
        "bytes": size,
        "objects": dict(zip(CLASS_NAMES, objects.tolist(), strict=True)),
        f"objects_with_{min_points}_points": dict(zip(CLASS_NAMES, seen.tolist(), strict=True)),
    }
    if rtmct_configs:
        from perception.data.trajectories import samples_from_sequences

        for cfg in rtmct_configs:
            s = samples_from_sequences(seqs, cfg)
            counts = np.bincount(s.cls, minlength=cfg.num_classes)
            out[f"rtmct_samples_{cfg.name}"] = {
                CLASS_NAMES[int(c)]: int(n) for c, n in zip(cfg.classes, counts, strict=True)
            }
    return out


def print_summary(summary: dict) -> None:
    from simval.bench.common import print_table

    rows = [["sequences", summary["sequences"]], ["frames", summary["frames"]], ["size (GB)", summary["bytes"] / 1e9]]
    for key, value in summary.items():
        if isinstance(value, dict):
            rows += [[f"{key}: {k}", v] for k, v in value.items()]
    print_table("dataset", ["", "value"], rows)
