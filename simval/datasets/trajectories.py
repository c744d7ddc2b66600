"""Trajectory datasets from simulator ground truth (no sensors): run scenarios, record every agent's and the robot's
world xy at each sensor frame, write one ``.npz`` per sequence; ``perception.prediction.data.samples_from_tracks``
turns them into RTMCT samples.

    python -m simval.datasets.trajectories --out runs/sim_traj --train 40 --val 5 --test 10

Sequence files: ``times (F,)`` s, ``track_ids (N,)``, ``labels (N,)`` ObjectClass, ``xy (N, F, 2)`` m,
``robot_xy (F, 2)`` m.
Splits are disjoint seed ranges (train from 0, val from 10000, test from 20000), so a held-out sequence never shares a
seed with training.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.prediction.config import RTMCTConfig
from perception.prediction.data import TrajectorySamples, samples_from_tracks
from simval.paths import SCENARIOS_DIR

SPLIT_SEED_BASE = {"train": 0, "val": 10_000, "test": 20_000}
MIN_MOTION = 0.2  # m over a window: agents moving less (parked cars, waiting pedestrians) are neighbours only


@dataclass
class TrackRecording:
    times: np.ndarray  # (F,) s
    track_ids: np.ndarray  # (N,)
    labels: np.ndarray  # (N,) ObjectClass
    xy: np.ndarray  # (N, F, 2) world xy of the box centres, m
    robot_xy: np.ndarray  # (F, 2) world xy of the wheelchair, m

    def save(self, path: Path) -> None:
        np.savez_compressed(path, **vars(self))

    @staticmethod
    def load(path: Path) -> TrackRecording:
        with np.load(path) as z:
            return TrackRecording(z["times"], z["track_ids"], z["labels"], z["xy"], z["robot_xy"])


def record_tracks(scenario_path: Path, seed: int, duration: float | None = None) -> TrackRecording:
    """Run one scenario from truth only and record the track histories at the sensor rate."""
    from simval.world import World, load_scenario

    scenario = load_scenario(scenario_path)
    world = World(scenario, seed=seed)
    period = scenario.frame_period
    steps = int(round((duration or scenario.duration) / period))
    for _ in range(steps):
        world.step(period)
    hist = world.history  # {track id: (F, 4) time, x, y, yaw}
    ids = np.array(sorted(hist), dtype=np.int64)
    truth = world.truth()
    label_of = dict(zip(truth.track_ids.tolist(), truth.labels.tolist(), strict=True))
    xy = np.stack([hist[int(t)][:, 1:3] for t in ids])
    robot = world.robot_history
    return TrackRecording(
        times=robot[:, 0],
        track_ids=ids,
        labels=np.array([label_of[int(t)] for t in ids]),
        xy=xy,
        robot_xy=robot[:, 1:3],
    )


def load_samples(cfg: RTMCTConfig, folder: Path | list[Path], stride: int = 2) -> TrajectorySamples:
    """RTMCT samples of every sequence file in ``folder`` (``scene`` = file index, sorted), or of the listed files."""
    files = list(folder) if isinstance(folder, list) else sorted(Path(folder).glob("*.npz"))
    if not files:
        raise ValueError(f"no trajectory recordings (*.npz) in {folder}")
    parts = []
    for i, f in enumerate(files):
        r = TrackRecording.load(f)
        s = samples_from_tracks(cfg, r.xy, r.labels, r.robot_xy, stride=stride, scene=i, min_motion=MIN_MOTION)
        if s is not None:
            parts.append(s)
    return TrajectorySamples.concat(parts)


def main(argv=None) -> int:
    from rich.progress import track

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", type=Path, default=SCENARIOS_DIR / "default.toml")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--train", type=int, default=40, help="sequences")
    p.add_argument("--val", type=int, default=5)
    p.add_argument("--test", type=int, default=10)
    p.add_argument("--duration", type=float, default=None, help="s per sequence (default: the scenario's)")
    args = p.parse_args(argv)
    jobs = [
        (split, SPLIT_SEED_BASE[split] + i) for split in ("train", "val", "test") for i in range(getattr(args, split))
    ]
    for split, seed in track(jobs, description="recording"):
        folder = args.out / split
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"seed_{seed:05d}.npz"
        if path.is_file():  # resumable
            continue
        record_tracks(args.scenario, seed, args.duration).save(path)
    print(f"wrote {len(jobs)} recordings under {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
