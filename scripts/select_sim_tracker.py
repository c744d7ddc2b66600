"""Choose SimpleTrack's simulator preset (``perception.tracking.config.sim_config``) for the oracle modes.

The oracle is a perfect detector of what the sensors see: an agent occluded from the LiDAR (and camera) is not in
its detections, so the tracker must carry the agent's identity across the gap. This script compares track life
cycles (``max_age``, ``min_hits``) and association gates on the oracle's detection streams:

1. training: one closed-loop run per (scenario, training seed) with sensors, the paper's tracker driving, records
   the oracle's detections, ego poses and truth; every candidate tracker is replayed on those streams and scored
   (CLEAR MOT / IDF1 against the truth the sensors saw, ``simval.report.scores.score_tracks``), pooled over the
   streams; the candidate with the highest pooled IDF1 (then fewer id switches) is chosen;
2. held-out: closed-loop runs on the held-out seeds, the paper's tracker driving; the paper's tracker and the
   chosen one replayed on their oracle streams, as they are and in the ``noisy-oracle`` mode (``--closed-loop``:
   also closed-loop runs driven by the chosen tracker). ``--stage test`` compares ``sim_config()`` alone.

Prints one table per stage (IDF1, id switches by cause, MOTA, pooled). Run on one core:

    taskset -c 0 .venv/bin/python scripts/select_sim_tracker.py [--scenarios corridor crowd] [--train-seeds 1 2 3]
        [--test-seeds 11 12 13] [--frames N] [--stage all|train|test] [--closed-loop] [--cache DIR] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from perception.core.types import Detections, Tracks, Truth  # noqa: E402
from perception.pipeline import PerceptionMode, Pipeline, PipelineConfig, perturb_detections  # noqa: E402
from perception.tracking.config import (  # noqa: E402
    Affinity,
    TrackerConfig,
    paper_diou_config,
    sim_config,
)
from perception.tracking.tracker import Tracker  # noqa: E402
from simval.loop import ClosedLoop, FrameRecord, LoopConfig, build_pipeline  # noqa: E402
from simval.metrics.tracking import MotCounts  # noqa: E402
from simval.report.scores import score_tracks  # noqa: E402
from simval.report.switches import CAUSES  # noqa: E402
from simval.world import load_scenario  # noqa: E402

LOOP = LoopConfig(camera_every=0)  # sensors on (LiDAR every frame); the camera snapshots do not change the truth


@dataclass
class Stream:
    """The oracle's input of one closed-loop run, frame by frame."""

    name: str
    truths: list[Truth]
    oracle: list[Detections]


def candidates() -> list[TrackerConfig]:
    """The paper's tracker with other track lives (max_age frames of 0.1 s, min_hits) and association gates."""
    base = paper_diou_config()
    gates = {"diou>-0.2": (Affinity.DIOU_3D, -0.2), "dist<2m": (Affinity.CENTRE_DISTANCE, -2.0)}
    out = []
    for max_age in (4, 20, 80, 160, 320):
        for min_hits in (2, 1):
            for gate, (affinity, thr) in gates.items():
                cls = tuple(
                    replace(
                        c,
                        max_age=max_age,
                        min_hits=min_hits,
                        affinity=affinity,
                        match_threshold=thr,
                        second_stage_threshold=thr,
                    )
                    for c in base.classes
                )
                out.append(replace(base, classes=cls, name=f"age{max_age}-hits{min_hits}-{gate}"))
    return out


def pipeline_with(tracker: TrackerConfig, mode: PerceptionMode = PerceptionMode.ORACLE) -> Pipeline:
    shipped, _ = build_pipeline(PipelineConfig(mode=mode))
    return Pipeline(shipped.config, tracker=Tracker(tracker), predictor=shipped.predictor)


def run_loop(scenario: str, seed: int, tracker: TrackerConfig, frames: int | None) -> list[FrameRecord]:
    """The records of a closed-loop run as each frame left them (the loop's own records let go of their truth and
    outputs once it has scored them)."""
    cfg = replace(LOOP, frames=frames)
    records = []
    with ClosedLoop(load_scenario(scenario), cfg, seed=seed, pipeline=pipeline_with(tracker)) as loop:
        loop.run(lambda rec, frame: records.append(replace(rec)))
    return records


def record(scenario: str, seed: int, frames: int | None, cache: Path | None = None) -> Stream:
    """The oracle stream of a closed-loop run driven by the paper's tracker (kept in ``cache`` if given)."""
    path = cache / f"{scenario}-{seed}-{frames or 'all'}.pkl" if cache is not None else None
    if path is not None and path.is_file():
        return pickle.loads(path.read_bytes())
    res = run_loop(scenario, seed, paper_diou_config(), frames)
    stream = Stream(f"{scenario}/{seed}", [r.truth for r in res], [r.oracle for r in res])
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps(stream))
    return stream


def replay(stream: Stream, tracker: TrackerConfig, noisy_seed: int | None = None) -> list[Tracks]:
    """The tracker on the stream's oracle detections (``noisy_seed``: perturbed as the noisy-oracle mode does)."""
    tr = Tracker(tracker)
    noise = PipelineConfig().noise
    out = []
    for i, (truth, dets) in enumerate(zip(stream.truths, stream.oracle, strict=True)):
        if noisy_seed is not None:
            rng = np.random.default_rng([noisy_seed, i])
            dets = perturb_detections(dets, noise, rng, ego_height=float(truth.ego_pose[2, 3]))
        out.append(tr.update(dets, truth.ego_pose, truth.timestamp))
    return out


class Pool:
    """Scores summed over sequences: CLEAR MOT counts and id switches by cause."""

    def __init__(self) -> None:
        self.mot = MotCounts()
        self.causes = dict.fromkeys(CAUSES, 0)

    def add(self, truths: list[Truth], tracks: list[Tracks]) -> None:
        scores, mot = score_tracks(truths, tracks, LOOP.oracle_range, LOOP.oracle_min_points)
        self.mot = self.mot + mot
        for c in CAUSES:
            self.causes[c] += scores[f"id_switches_{c}"]

    def row(self) -> dict:
        return {
            "IDF1": 100 * self.mot.idf1,
            "id_switches": self.mot.num_switches,
            **{f"sw_{c}": n for c, n in self.causes.items()},
            "MOTA": 100 * self.mot.mota,
            "objects": self.mot.num_unique_objects,
        }


def print_table(title: str, rows: dict[str, dict]) -> None:
    print(f"\n{title}")
    head = f"{'tracker':<36} {'IDF1':>6} {'id sw':>6} {'occl.':>6} {'range':>6} {'assoc':>6} {'MOTA':>6}"
    print(head)
    print("-" * len(head))
    for name, r in rows.items():
        print(
            f"{name:<36} {r['IDF1']:6.1f} {r['id_switches']:6d} {r['sw_occlusion']:6d} {r['sw_out_of_range']:6d} "
            f"{r['sw_association']:6d} {r['MOTA']:6.1f}"
        )
    sys.stdout.flush()


def train(args, t0: float) -> TrackerConfig:
    """Stage 1: replay every candidate on the training streams; print the table; return the choice."""
    streams = []
    for sc in args.scenarios:
        for seed in args.train_seeds:
            streams.append(record(sc, seed, args.frames, args.cache))
            print(f"recorded {streams[-1].name}: {len(streams[-1].truths)} frames ({time.perf_counter() - t0:.0f} s)")
    rows = {}
    for cand in candidates():
        pool = Pool()
        for s in streams:
            pool.add(s.truths, replay(s, cand))
        rows[cand.name] = pool.row()
    print_table(
        f"training seeds {args.train_seeds} of {', '.join(args.scenarios)}: replayed oracle streams, pooled", rows
    )
    best = max(rows, key=lambda k: (round(rows[k]["IDF1"], 6), -rows[k]["id_switches"]))
    print(f"\nchosen on the training seeds: {best} ({time.perf_counter() - t0:.0f} s)")
    args.results["train"], args.results["chosen"] = rows, best
    return next(c for c in candidates() if c.name == best)


def test(args, chosen: TrackerConfig, t0: float) -> None:
    """Stage 2: held-out closed-loop runs driven by the paper's tracker, every contender replayed on their oracle
    streams (oracle and noisy-oracle); with ``--closed-loop`` also runs driven by each contender."""
    contenders = {"paper-diou": paper_diou_config(), chosen.name: chosen}
    replay_pools = {k: Pool() for k in contenders}
    noisy_pools = {k: Pool() for k in contenders}
    loop_pools = {k: Pool() for k in contenders}
    per_run = []
    for sc in args.scenarios:
        for seed in args.test_seeds:
            res = run_loop(sc, seed, paper_diou_config(), args.frames)
            stream = Stream(f"{sc}/{seed}", [r.truth for r in res], [r.oracle for r in res])
            for name, cfg in contenders.items():
                tracks = replay(stream, cfg)
                replay_pools[name].add(stream.truths, tracks)
                noisy_pools[name].add(stream.truths, replay(stream, cfg, noisy_seed=seed))
                one = Pool()
                one.add(stream.truths, tracks)
                per_run.append({"scenario": sc, "seed": seed, "tracker": name, **one.row()})
                if args.closed_loop:
                    own = res if name == "paper-diou" else run_loop(sc, seed, cfg, args.frames)
                    loop_pools[name].add([r.truth for r in own], [r.output.tracks for r in own])
            print(f"held-out {sc}/{seed} done ({time.perf_counter() - t0:.0f} s)")
    tables = {
        "test_oracle": ("oracle streams of the paper-diou closed-loop runs, replayed", replay_pools),
        "test_noisy_oracle": ("the same streams in the noisy-oracle mode, replayed", noisy_pools),
    }
    if args.closed_loop:
        tables["test_closed_loop"] = ("closed-loop runs, each driven by its tracker", loop_pools)
    for key, (what, pools) in tables.items():
        rows = {k: v.row() for k, v in pools.items()}
        print_table(f"held-out seeds {args.test_seeds} of {', '.join(args.scenarios)}: {what}, pooled", rows)
        args.results[key] = rows
    print("\nper held-out run (oracle stream):")
    for r in per_run:
        print(
            f"  {r['scenario']:<9} {r['seed']:>3} {r['tracker']:<36} IDF1 {r['IDF1']:5.1f}  id sw {r['id_switches']:3d}"
            f"  MOTA {r['MOTA']:5.1f}"
        )
    args.results["per_run"] = per_run


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenarios", nargs="+", default=["corridor", "crowd"])
    p.add_argument("--train-seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--test-seeds", type=int, nargs="+", default=[11, 12, 13])
    p.add_argument("--frames", type=int, default=None, help="frames per run (default: the scenario's duration)")
    p.add_argument("--stage", choices=("all", "train", "test"), default="all", help="test alone compares sim_config()")
    p.add_argument("--closed-loop", action="store_true", help="held-out: also closed-loop runs per contender")
    p.add_argument("--cache", type=Path, default=None, help="keep the training streams here (pickles) for reruns")
    p.add_argument("--json", type=Path, default=None, help="also write the tables as JSON")
    args = p.parse_args()
    import torch

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    args.results = {}
    chosen = train(args, t0) if args.stage in ("all", "train") else sim_config()
    if args.stage != "train":
        if chosen.classes == sim_config().classes:
            chosen = sim_config()
        else:
            print(f"note: sim_config() ({sim_config().name}) is not the choice; comparing the choice")
        test(args, chosen, t0)
    print(f"\n{time.perf_counter() - t0:.0f} s")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        meta = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "results"}
        args.json.write_text(json.dumps({**args.results, "args": meta}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
