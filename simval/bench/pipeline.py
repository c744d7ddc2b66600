"""``simval bench pipeline``: the closed loop's speed on the default scenario.

1. Per-stage latency of the full pipeline (UniMT -> SimpleTrack -> RTMCT / the CV baseline when no RTMCT weights are
   shipped) on the sensor frames of the default scenario: median ms per frame after ``--warmup`` frames, on one CPU
   thread, and on CUDA too when a device is present. UniMT runs untrained weights until a trained model is shipped
   (the latency does not depend on the weights' values; detection counts after score thresholds do, a little).
2. Frames per second of the whole loop (world, sensors, pipeline, planner) in each perception mode: median per-frame
   wall time over ``--frames`` frames (oracle modes with LiDAR every frame and the camera every 10th; without sensors;
   full with the camera every frame).
3. Steps per second of the gymnasium environments with oracle perception and no camera: median over ``--repeats``
   runs of ``--env-steps`` steps (goal: at least 100 steps/s on one core), per wall second and per CPU second of
   the thread (on a loaded machine wall time includes the waits for a core; CPU time is what one core spends).
Everything runs in one process with ``torch.set_num_threads(1)``; medians of repeated timings.
"""

from __future__ import annotations

import statistics
import time

NAME = "pipeline"
HELP = "closed loop: per-stage latency of the full pipeline, loop frames/s per perception mode, env steps/s"


def add_arguments(parser) -> None:
    parser.add_argument("--scenario", default="default", help="scenario (default: default)")
    parser.add_argument("--frames", type=int, default=30, help="timed loop frames per oracle mode (default 30)")
    parser.add_argument("--full-frames", type=int, default=6, help="timed frames of the full pipeline (default 6)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed frames first (default 2)")
    parser.add_argument("--env-steps", type=int, default=100, help="steps per environment run (default 100)")
    parser.add_argument("--repeats", type=int, default=3, help="environment runs (default 3)")
    parser.add_argument("--envs", nargs="+", default=["simval/WheelchairPlaza-v0", "simval/WheelchairCrowd-v0"])


def _loop_frames(scenario, cfg, frames: int, warmup: int, device: str = "cpu"):
    """Per-frame wall times (s) and records of the loop after warm-up."""
    from simval.loop import ClosedLoop, build_pipeline

    pipeline, notes = build_pipeline(cfg.perception, device=device)
    times, recs = [], []
    with ClosedLoop(scenario, cfg, pipeline=pipeline) as loop:
        for i in range(warmup + frames):
            t0 = time.perf_counter()
            rec = loop.step()
            if i >= warmup:
                times.append(time.perf_counter() - t0)
                recs.append(rec)
    return times, recs, notes


def stage_latency(scenario, frames: int, warmup: int, device: str) -> dict:
    from perception.pipeline import PerceptionMode, PipelineConfig
    from simval.loop import LoopConfig

    cfg = LoopConfig(perception=PipelineConfig(mode=PerceptionMode.FULL), camera_every=1)
    _, recs, notes = _loop_frames(scenario, cfg, frames, warmup, device)
    med = {s: statistics.median(getattr(r.output.times, s) for r in recs) for s in ("detect", "track", "predict")}
    med["total"] = statistics.median(r.output.times.total for r in recs)
    med["detections"] = statistics.median(len(r.output.detections) for r in recs)
    return {"device": device, "frames": frames, "median_ms": med, "notes": notes}


def loop_fps(scenario, frames: int, full_frames: int, warmup: int) -> list[dict]:
    from perception.pipeline import PerceptionMode, PipelineConfig
    from simval.loop import LoopConfig

    cases = [
        ("oracle", "LiDAR + camera/10", LoopConfig(perception=PipelineConfig(mode=PerceptionMode.ORACLE)), frames),
        (
            "noisy-oracle",
            "LiDAR + camera/10",
            LoopConfig(perception=PipelineConfig(mode=PerceptionMode.NOISY_ORACLE)),
            frames,
        ),
        ("oracle", "none", LoopConfig(perception=PipelineConfig(mode=PerceptionMode.ORACLE), sensors=False), frames),
        (
            "full",
            "LiDAR + camera",
            LoopConfig(perception=PipelineConfig(mode=PerceptionMode.FULL), camera_every=1),
            full_frames,
        ),
    ]
    rows = []
    for mode, sensors, cfg, n in cases:
        times, recs, _ = _loop_frames(scenario, cfg, n, warmup)
        med = statistics.median(times)
        rows.append(
            {
                "mode": mode,
                "sensors": sensors,
                "frames": n,
                "median_frame_ms": med * 1e3,
                "fps": 1.0 / med,
                "sensors_ms": statistics.median(r.sensor_ms for r in recs),
                "perception_ms": statistics.median(r.output.times.total for r in recs),
                "plan_ms": statistics.median(r.plan_ms for r in recs),
            }
        )
    return rows


def env_steps(env_id: str, steps: int, repeats: int) -> dict:
    import gymnasium as gym
    import numpy as np

    import simval.envs  # noqa: F401  (registers the ids)

    env = gym.make(env_id)
    rates, cpu_rates = [], []
    for r in range(repeats):
        env.reset(seed=r)
        t0, c0 = time.perf_counter(), time.thread_time()
        for i in range(steps):
            _, _, term, trunc, _ = env.step(np.array([0.8, 0.3 * np.sin(i / 10)], np.float32))
            if term or trunc:
                env.reset(seed=100 + r)
        rates.append(steps / (time.perf_counter() - t0))
        cpu_rates.append(steps / max(time.thread_time() - c0, 1e-9))
    env.close()
    return {
        "env": env_id,
        "steps": steps,
        "repeats": repeats,
        "median_steps_per_s": statistics.median(rates),
        "min_steps_per_s": min(rates),
        "median_steps_per_cpu_s": statistics.median(cpu_rates),
        "goal_steps_per_s": 100.0,
    }


def main(args) -> int:
    import torch

    from simval.bench.common import machine_info, print_table, write_json
    from simval.world import load_scenario

    torch.set_num_threads(1)
    scenario = load_scenario(args.scenario)
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    latency = [stage_latency(scenario, args.full_frames, args.warmup, d) for d in devices]
    print_table(
        f"full pipeline on {scenario.name}: median ms per frame (UniMT -> SimpleTrack -> predictor)",
        ("device", "detect", "track", "predict", "total", "detections"),
        [
            (
                x["device"],
                *(float(x["median_ms"][k]) for k in ("detect", "track", "predict", "total")),
                x["median_ms"]["detections"],
            )
            for x in latency
        ],
    )
    for n in latency[0]["notes"]:
        print(f"note: {n}")
    fps = loop_fps(scenario, args.frames, args.full_frames, args.warmup)
    print_table(
        "closed loop frames per second (one thread)",
        ("perception", "sensors", "frames", "ms / frame", "frames/s", "sensors ms", "perception ms", "plan ms"),
        [
            (
                r["mode"],
                r["sensors"],
                r["frames"],
                r["median_frame_ms"],
                r["fps"],
                r["sensors_ms"],
                r["perception_ms"],
                r["plan_ms"],
            )
            for r in fps
        ],
    )
    envs = [env_steps(e, args.env_steps, args.repeats) for e in args.envs]
    print_table(
        "gymnasium env steps per second (oracle perception, no camera, one thread; goal >= 100)",
        ("env", "steps / wall s (median)", "steps / wall s (min)", "steps / CPU s (median)"),
        [(e["env"], e["median_steps_per_s"], e["min_steps_per_s"], e["median_steps_per_cpu_s"]) for e in envs],
    )
    write_json(
        args.json,
        {
            "benchmark": NAME,
            "machine": machine_info(),
            "scenario": scenario.name,
            "stage_latency": latency,
            "loop": fps,
            "envs": envs,
        },
    )
    return 0
