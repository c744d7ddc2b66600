"""``simval bench predictor``: latency of one RTMCT prediction call (pre-processing + forward + back to the world) for
10 / 50 / 100 agents in a frame, median of repeated runs. Goal: <= 5 ms at 50 agents on the CPU (paper: 4.3 ms on an
RTX 3060)."""

from __future__ import annotations

import argparse

import numpy as np

NAME = "predictor"
HELP = "RTMCT prediction latency per frame for 10/50/100 agents"
GOAL_MS = 5.0  # at 50 agents


def add_arguments(p: argparse.ArgumentParser) -> None:
    from simval.paths import WEIGHTS_DIR

    p.add_argument("--weights", default=WEIGHTS_DIR / "rtmct" / "sim.pt")
    p.add_argument("--agents", type=int, nargs="+", default=[10, 50, 100])
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--threads", type=int, default=1)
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


def main(args) -> int:
    from dataclasses import replace
    from pathlib import Path

    import torch

    from perception.prediction.config import SIM
    from perception.prediction.model import RTMCT
    from perception.prediction.predictor import Predictor, load_model
    from perception.prediction.preprocess import build_agent_batch
    from simval.bench.common import machine_info, print_table, time_calls_interleaved
    from simval.commands.bench import write_json

    torch.set_num_threads(args.threads)
    weights = Path(args.weights)
    if weights.is_file():
        model = load_model(weights)
    else:  # latency does not depend on the weights' values
        print(f"{weights} not found: timing an untrained model of the sim config")
        model = RTMCT(SIM).eval()
    cfg = model.cfg
    # the shipped model on the fast path, the same on the readable reference path (forward_reference on
    # cfg.max_neighbors slots: the baseline of the speed-up), and the paper's width (d_model 128, FFN 256)
    variants = {"shipped": Predictor(model, top_k=5), "shipped, reference path": Predictor(model, top_k=5, fast=False)}
    if cfg.d_model != 128:
        variants["d_model 128"] = Predictor(RTMCT(replace(cfg, d_model=128, ffn_dim=256)), top_k=5)
    rng = np.random.default_rng(args.seed)
    rows, out = [], {}
    robot_cls = np.array([cfg.robot_slot])
    for n in args.agents:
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
        timings = time_calls_interleaved(calls, repeats=args.repeats, warmup=3)
        for name in variants:
            total, pre, fwd = (timings[f"{name}/{part}"] for part in ("total", "pre", "forward"))
            b = batches[variants[name].fast]
            rows.append(
                [name, n, total.median_ms, total.cpu_median_ms, pre.cpu_median_ms, fwd.median_ms, fwd.cpu_median_ms]
                + [total.min_s * 1e3, total.max_s * 1e3]
            )
            out.setdefault(name, {})[n] = {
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
    print_table(
        f"RTMCT predictor latency in ms, median of {args.repeats} interleaved runs ({args.threads} thread(s), top-5 "
        "modes)",
        ["model", "agents", "total", "total CPU", "pre-process CPU", "forward", "forward CPU", "min", "max"],
        rows,
        width=160,
    )
    speedup = {}
    for n in args.agents:
        fast, ref = out["shipped"][n], out["shipped, reference path"][n]
        speedup[n] = {
            "total": ref["total_ms"] / fast["total_ms"],
            "total_cpu": ref["total_cpu_ms"] / fast["total_cpu_ms"],
        }
        print(
            f"{n} agents: fast path {fast['total_ms']:.2f} ms (CPU {fast['total_cpu_ms']:.2f}), reference path "
            f"{ref['total_ms']:.2f} ms (CPU {ref['total_cpu_ms']:.2f}): x{speedup[n]['total']:.2f} "
            f"(CPU x{speedup[n]['total_cpu']:.2f})"
        )
    goal = out["shipped"].get(50, {}).get("total_ms")
    if goal is not None:
        print(f"50 agents: {goal:.2f} ms (goal <= {GOAL_MS} ms): {'met' if goal <= GOAL_MS else 'NOT met'}")
    write_json(
        args.json,
        {
            "benchmark": NAME,
            "machine": machine_info(),
            "weights": str(weights),
            "d_model": cfg.d_model,
            "results": out,
            "speedup_vs_reference_path": speedup,
        },
    )
    return 0
