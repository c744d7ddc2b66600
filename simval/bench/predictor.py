"""``simval bench predictor``: latency of one RTMCT prediction call (pre-processing + forward + back to the world) for
10 / 50 / 100 agents in a frame, median of repeated runs. Goal: <= 5 ms at 50 agents on the CPU (paper: 4.3 ms on an
RTX 3060)."""

from __future__ import annotations

import argparse

import numpy as np

NAME = "predictor"
HELP = "RTMCT prediction latency per frame for 10/50/100 agents"
GOAL_MS = 5.0  # at 50 agents
PIPELINE = "shipped, as the pipeline calls it"  # Predictor defaults (1 torch thread during the call)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from simval.paths import WEIGHTS_DIR

    p.add_argument("--weights", default=WEIGHTS_DIR / "rtmct" / "sim.pt")
    p.add_argument("--agents", type=int, nargs="+", default=[10, 50, 100])
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument(
        "--threads",
        type=int,
        nargs="+",
        default=[1, 2],
        help="torch thread counts to time, in turn (the pipeline runs with torch's default, one per core)",
    )
    p.add_argument("--seed", type=int, default=0)


def make_frame(cfg, n: int, rng: np.random.Generator):
    """n agents of mixed classes walking / riding / driving straight in a 30 m x 30 m area, plus the robot."""
    labels = np.asarray(cfg.classes)[rng.integers(0, cfg.num_classes, n)]
    speed = np.asarray(cfg.speed_scale)[[cfg.class_slot(int(c)) for c in labels]] * rng.uniform(0.5, 1.5, n)
    heading = rng.uniform(-np.pi, np.pi, n)
    start = rng.uniform(-15, 15, size=(n, 2))
    t = np.arange(cfg.obs_len)[None, :, None]
    hist = start[:, None] + t * (speed[:, None] * np.stack([np.cos(heading), np.sin(heading)], -1))[:, None]
    hist[rng.random(n) < 0.3, : cfg.obs_len // 2] = np.nan  # some young tracks
    robot = np.stack([np.linspace(-1, 0, cfg.obs_len), np.zeros(cfg.obs_len)], -1)
    return hist, labels, robot


def load_variants(weights_path) -> tuple:
    """(weights path, model config, {name: Predictor}) of the models timed."""
    from dataclasses import replace
    from pathlib import Path

    import torch

    from perception.prediction.config import SIM
    from perception.prediction.model import RTMCT
    from perception.prediction.predictor import Predictor, load_model

    weights = Path(weights_path)
    if weights.is_file():
        model = load_model(weights)
    else:  # latency does not depend on the weights' values
        print(f"{weights} not found: timing an untrained model of the sim config")
        model = RTMCT(SIM).eval()
    cfg = model.cfg
    # the shipped model on the fast path, the same on the readable reference path (forward_reference on
    # cfg.max_neighbors slots: the baseline of the speed-up), and untrained models of other widths: the previous
    # simulator width (d_model 64, 4 heads, FFN 128) and the paper's (d_model 128, FFN 256)
    # threads=None: each at the thread count set by the loop below; "as the pipeline calls it" is the Predictor's
    # default (one thread during the call, whatever the process's setting)
    variants = {
        "shipped": Predictor(model, top_k=5, threads=None),
        "shipped, reference path": Predictor(model, top_k=5, fast=False, threads=None),
        PIPELINE: Predictor(model, top_k=5),
    }
    for d, h, f in ((64, 4, 128), (128, 4, 256)):
        if (cfg.d_model, cfg.num_heads, cfg.ffn_dim) != (d, h, f):
            torch.manual_seed(0)
            other = RTMCT(replace(cfg, d_model=d, num_heads=h, ffn_dim=f))
            variants[f"d_model {d} / {h} heads / FFN {f}"] = Predictor(other, top_k=5, threads=None)
    return weights, cfg, variants


def time_frame(cfg, variants: dict, n: int, rng: np.random.Generator, repeats: int) -> dict:
    """One frame of ``n`` agents: per variant, the total, pre-processing and forward timings and the batch it used."""
    import torch

    from perception.prediction.preprocess import build_agent_batch
    from simval.bench.common import time_calls_interleaved

    robot_cls = np.array([cfg.robot_slot])
    hist, labels, robot = make_frame(cfg, n, rng)
    slots = np.array([cfg.class_slot(int(c)) for c in labels])
    batches = {fast: build_agent_batch(cfg, hist, slots, robot[None], robot_cls, compact=fast) for fast in (1, 0)}
    calls = {}
    for name, pred in variants.items():
        b = batches[pred.fast]
        inputs = [torch.as_tensor(a) for a in (b.obs, b.cls, b.nbr, b.nbr_cls, b.nbr_mask)]
        forward = pred.model.forward_fast if pred.fast else pred.model.forward_reference

        def full(hist=hist, labels=labels, robot=robot, pred=pred):
            return pred.predict(hist, labels, robot_history=robot)

        def pre(hist=hist, slots=slots, robot=robot, fast=pred.fast):
            return build_agent_batch(cfg, hist, slots, robot[None], robot_cls, compact=fast)

        def fwd(inputs=inputs, forward=forward):
            with torch.inference_mode():
                forward(*inputs)

        calls.update({f"{name}/total": full, f"{name}/pre": pre, f"{name}/forward": fwd})
    timings = time_calls_interleaved(calls, repeats=repeats, warmup=3)
    return {
        name: (*(timings[f"{name}/{part}"] for part in ("total", "pre", "forward")), batches[variants[name].fast])
        for name in variants
    }


def main(args) -> int:
    import torch

    from simval.bench.common import machine_info, print_table, write_json

    pipeline_threads = torch.get_num_threads()  # torch's default, what `simval run` uses (one per core)
    weights, cfg, variants = load_variants(args.weights)
    rows, out = [], {}
    for threads in args.threads:
        torch.set_num_threads(threads)
        rng = np.random.default_rng(args.seed)  # the same frames for every thread count
        for n in args.agents:
            for name, (total, pre, fwd, b) in time_frame(cfg, variants, n, rng, args.repeats).items():
                rows.append(
                    [name, threads, n, total.median_ms, total.cpu_median_ms, pre.cpu_median_ms, fwd.median_ms]
                    + [fwd.cpu_median_ms, total.min_s * 1e3, total.max_s * 1e3]
                )
                out.setdefault(str(threads), {}).setdefault(name, {})[n] = {
                    "total_ms": total.median_ms,
                    "total_cpu_ms": total.cpu_median_ms,
                    "preprocess_ms": pre.median_ms,
                    "preprocess_cpu_ms": pre.cpu_median_ms,
                    "forward_ms": fwd.median_ms,
                    "forward_cpu_ms": fwd.cpu_median_ms,
                    "total_min_ms": total.min_s * 1e3,
                    "total_max_ms": total.max_s * 1e3,
                    "mean_neighbours": float(b.nbr_mask.sum(1).mean()),
                    "neighbour_slots": int(b.nbr.shape[1]),
                }
    torch.set_num_threads(pipeline_threads)
    print_table(
        f"RTMCT predictor latency in ms, median of {args.repeats} interleaved runs (top-5 modes; CPU: this process's "
        "CPU time, all threads)",
        ["model", "threads", "agents", "total", "total CPU", "pre-process CPU", "forward", "forward CPU", "min", "max"],
        rows,
        width=170,
    )
    speedup = print_speedups(args.threads, args.agents, out)
    goal = print_goal(args.threads, out, pipeline_threads)
    write_json(
        args.json,
        {
            "benchmark": NAME,
            "machine": machine_info(),
            "weights": str(weights),
            "d_model": cfg.d_model,
            "num_heads": cfg.num_heads,
            "ffn_dim": cfg.ffn_dim,
            "pipeline_threads": pipeline_threads,
            "results_by_threads": out,
            "speedup_vs_reference_path": speedup,
            "goal_ms": GOAL_MS,
            "pipeline_total_ms_at_50_agents": goal,  # by the process thread setting
        },
    )
    return 0


def print_speedups(thread_counts, agent_counts, out: dict) -> dict:
    """Fast path against the reference path of the shipped model, printed and returned by thread count and agents."""
    speedup: dict = {}
    for threads in thread_counts:
        res = out[str(threads)]
        for n in agent_counts:
            fast, ref = res["shipped"][n], res["shipped, reference path"][n]
            speedup.setdefault(str(threads), {})[n] = {
                "total": ref["total_ms"] / fast["total_ms"],
                "total_cpu": ref["total_cpu_ms"] / fast["total_cpu_ms"],
            }
            ratio = ref["total_ms"] / fast["total_ms"]
            print(
                f"{threads} thread(s), {n} agents: fast path {fast['total_ms']:.2f} ms "
                f"(CPU {fast['total_cpu_ms']:.2f}), reference path {ref['total_ms']:.2f} ms: x{ratio:.2f}"
            )
    return speedup


def print_goal(thread_counts, out: dict, pipeline_threads: int) -> dict:
    """The 50-agent latency as the pipeline calls it against ``GOAL_MS``, by process thread setting."""
    goal = {}
    for threads in thread_counts:
        ms = out[str(threads)][PIPELINE].get(50, {}).get("total_ms")
        if ms is not None:
            goal[str(threads)] = ms
            where = "the pipeline's process setting" if threads == pipeline_threads else "another process setting"
            print(
                f"50 agents as the pipeline calls it (Predictor: 1 thread during the call), process at {threads} "
                f"thread(s) ({where}): {ms:.2f} ms (goal <= {GOAL_MS} ms): {'met' if ms <= GOAL_MS else 'NOT met'}"
            )
    return goal
