"""ETH/UCY pedestrian data (``../shared/data/eth_ucy``) with the Social-GAN leave-one-scene-out splits and windowing.

Files are tab-separated ``frame  ped_id  x  y`` (metres, 0.4 s between annotated frames). A split folder
(``eth``, ``hotel``, ``univ``, ``zara1``, ``zara2``) holds ``train/``, ``val/`` and ``test/``: the test scene is the one
left out.

Social-GAN windowing: windows of ``obs_len + pred_len`` consecutive annotated frames, sliding by one frame; a pedestrian
is evaluated only if present in all frames of the window, and a window is kept only if at least ``min_peds`` (2: the
Social-GAN code keeps windows with *more than one* such pedestrian) are. Neighbours are all pedestrians seen in the
observed part of the same window. The files skip frames where nobody is annotated, and a window over such a gap
joins positions seconds apart as if 0.4 s apart: training windows (the RTMCT sample rule) never span a gap
(``window_starts``). Evaluation windows keep Social-GAN's protocol, gaps included, so that figures compare with the
published ones (``gaps=False`` drops them there too).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.prediction.config import RTMCTConfig
from perception.prediction.data import TrajectorySamples, sample_targets, samples_from_window

SPLITS: tuple[str, ...] = ("eth", "hotel", "univ", "zara1", "zara2")
PARTS: tuple[str, ...] = ("train", "val", "test")


@dataclass
class SceneTracks:
    """All pedestrians of one file as a dense array."""

    path: Path
    frames: np.ndarray  # (F,) sorted unique frame numbers
    ped_ids: np.ndarray  # (P,)
    pos: np.ndarray  # (P, F, 2) metres, NaN where absent


def read_scene(path: Path) -> SceneTracks:
    path = Path(path)
    try:
        data = np.loadtxt(path, delimiter="\t", ndmin=2)
    except ValueError as exc:
        raise ValueError(f"{path}: not a 'frame<TAB>ped_id<TAB>x<TAB>y' file ({exc})") from None
    if data.shape[1] != 4:
        raise ValueError(f"{path}: expected 4 tab-separated columns (frame, ped_id, x, y), got {data.shape[1]}")
    if not np.all(np.isfinite(data)):
        row = int(np.argwhere(~np.isfinite(data))[0, 0])
        raise ValueError(f"{path}: line {row + 1} is not finite: {data[row].tolist()}")
    frames, fi = np.unique(data[:, 0], return_inverse=True)
    ped_ids, pi = np.unique(data[:, 1], return_inverse=True)
    pos = np.full((len(ped_ids), len(frames), 2), np.nan)
    pos[pi, fi] = data[:, 2:4]
    return SceneTracks(path, frames, ped_ids, pos)


def split_files(root: Path, split: str, part: str) -> list[Path]:
    """The files of ``root/split/part`` (sorted). ValueError naming the folder when unknown or empty."""
    if split not in SPLITS or part not in PARTS:
        raise ValueError(f"ETH/UCY: unknown split/part {split!r}/{part!r}; splits {SPLITS}, parts {PARTS}")
    folder = Path(root) / split / part
    files = sorted(folder.glob("*.txt"))
    if not files:
        raise ValueError(f"ETH/UCY: no .txt files in {folder}")
    return files


def frame_step(frames: np.ndarray) -> float:
    """The file's annotation step in frame numbers: the most common difference between consecutive frames."""
    d = np.diff(np.asarray(frames, dtype=np.float64))
    if len(d) == 0:
        return 1.0
    values, counts = np.unique(d, return_counts=True)
    return float(values[np.argmax(counts)])


def window_starts(frames: np.ndarray, seq_len: int, gaps: bool = False) -> list[int]:
    """Starts of the windows of ``seq_len`` consecutive annotated frames; unless ``gaps``, only those that span no
    time gap (every step between their frame numbers is the file's ``frame_step``)."""
    frames = np.asarray(frames, dtype=np.float64)
    n = len(frames) - seq_len + 1
    if n <= 0:
        return []
    if gaps:
        return list(range(n))
    irregular = np.concatenate([[0], np.cumsum(~np.isclose(np.diff(frames), frame_step(frames)))])
    return [s for s in range(n) if irregular[s + seq_len - 1] == irregular[s]]


def sgan_targets(window: np.ndarray) -> np.ndarray:
    """(P, seq_len, 2) -> (P,) bool: present in every frame of the window."""
    return np.isfinite(window).all(-1).all(-1)


def scene_samples(
    cfg: RTMCTConfig,
    scene: SceneTracks,
    social_gan: bool = True,
    min_peds: int = 2,
    scene_index: int = 0,
    gaps: bool | None = None,
) -> TrajectorySamples | None:
    """Samples of every window of one scene.

    social_gan=True: targets are pedestrians present in all frames of windows with at least ``min_peds`` of them
    (evaluation protocol). False: the RTMCT sample rule (current + previous + all future known), every window.
    ``gaps``: keep windows spanning a time gap (default: only under the evaluation protocol, as Social-GAN does).
    """
    seq_len = cfg.obs_len + cfg.pred_len
    gaps = social_gan if gaps is None else gaps
    parts = []
    for s in window_starts(scene.frames, seq_len, gaps):
        win = scene.pos[:, s : s + seq_len]  # (P, seq_len, 2)
        present = np.isfinite(win).all(-1).any(-1)
        win = win[present]
        if social_gan:
            targets = sgan_targets(win)
            if targets.sum() < min_peds:
                continue
        else:
            targets = sample_targets(win, cfg.obs_len)
        cls = np.zeros(len(win), dtype=np.int64)
        part = samples_from_window(cfg, win, cls, targets, scene=scene_index)
        if part is not None:
            parts.append(part)
    return TrajectorySamples.concat(parts) if parts else None


def load_split(
    cfg: RTMCTConfig,
    root: Path,
    split: str,
    part: str,
    social_gan: bool = True,
    min_peds: int = 2,
    gaps: bool | None = None,
) -> TrajectorySamples:
    """All samples of ``root/split/part``; ``scene`` indexes the sorted files of that folder; ``gaps`` as in
    ``scene_samples``."""
    parts = []
    for i, path in enumerate(split_files(root, split, part)):
        s = scene_samples(cfg, read_scene(path), social_gan, min_peds, scene_index=i, gaps=gaps)
        if s is not None:
            parts.append(s)
    if not parts:
        raise ValueError(f"ETH/UCY {split}/{part}: no windows of {cfg.obs_len + cfg.pred_len} frames")
    return TrajectorySamples.concat(parts)
