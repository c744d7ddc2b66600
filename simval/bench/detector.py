"""``simval bench detector``: UniMT per-stage latency, parameters and peak memory per configuration.

Each configuration runs in a fresh spawned process (so its peak RSS is its own) on a synthetic 16-beam frame with
painted camera images. Stages: voxelisation + VFE, sparse conv, image backbone + FPN, MME, BEV backbone, decoder +
decoding; ``end_to_end`` is ``Detector(frame)`` including input conversion. Medians of ``--repeats`` runs.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp

NAME = "detector"
HELP = "UniMT detector: per-stage latency, parameters, peak memory per config (CPU, and CUDA when present)"
DEFAULT_CONFIGS = ("wheelchair_cpu", "wheelchair")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--configs", nargs="+", default=list(DEFAULT_CONFIGS), help="settings from CONFIGS")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch thread counts to measure")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-cuda", action="store_true", help="skip CUDA even when available")
    parser.add_argument("--no-scan", action="store_true", help="skip the selective-scan kernel comparison")


SCAN_SIZES = ((6, 512), (10, 1024), (8, 4096))  # (groups, length) at D = 256 channels, N = 16 states


def _median_cpu_time(fn, repeats: int) -> float:
    """Median process CPU time of ``fn`` in ms (all threads summed)."""
    import statistics
    import time

    samples = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        samples.append(time.process_time() - t0)
    return statistics.median(samples) * 1e3


def _scan_fwd_bwd(u, dt, a, b, c) -> None:
    from perception.ops.selective_scan import selective_scan_cpu

    selective_scan_cpu(u, dt, a, b, c).sum().backward()


def _scan_bench(repeats: int, threads: int) -> list[dict]:
    """Selective scan: readable reference vs fused C++ (forward; forward + backward) at the sizes of an MME block."""
    from functools import partial

    import torch

    from perception.ops.selective_scan import selective_scan_cpu
    from perception.ops.selective_scan_ref import selective_scan_ref
    from simval.bench.common import time_call

    torch.set_num_threads(threads)
    g = torch.Generator().manual_seed(0)
    out = []
    for k, length in SCAN_SIZES:
        u = torch.randn(k, 256, length, generator=g)
        dt = torch.rand(k, 256, length, generator=g) * 0.1
        a = -torch.rand(256, 16, generator=g) - 0.5
        b, c = torch.randn(k, 16, length, generator=g), torch.randn(k, 16, length, generator=g)
        row = {"groups": k, "length": length, "threads": threads}
        with torch.no_grad():
            row["cpp_fwd_ms"] = time_call(partial(selective_scan_cpu, u, dt, a, b, c), repeats).median_ms
            if length <= 1024:
                ref = partial(selective_scan_ref, u, dt, a, b, c)
                row["ref_fwd_ms"] = time_call(ref, max(1, repeats // 2)).median_ms
        fb = partial(_scan_fwd_bwd, u.clone().requires_grad_(), dt, a, b, c)
        row["cpp_fwd_bwd_ms"] = time_call(fb, repeats).median_ms
        with torch.no_grad():
            row["cpp_fwd_cpu_time_ms"] = _median_cpu_time(partial(selective_scan_cpu, u, dt, a, b, c), repeats)
        out.append(row)
    return out


def _measure(name: str, device: str, repeats: int, threads: int, seed: int) -> dict:
    import os
    import resource
    import statistics
    import time

    import numpy as np
    import torch

    from perception.detection.config import CONFIGS
    from perception.detection.detector import Detector
    from perception.detection.inputs import frames_to_inputs
    from perception.detection.postprocess import decode_detections
    from perception.detection.synthetic import synthetic_frame
    from simval.bench.common import time_call

    if threads:
        torch.set_num_threads(threads)
    cfg = CONFIGS[name]()
    frame, _ = synthetic_frame(
        np.random.default_rng(seed), cfg.voxel.point_range, image_hw=(480, 640), num_cameras=cfg.image.num_cameras
    )
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    det = Detector(cfg, seed=seed, device=device)
    m = det.model.eval()
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)

    cpu_ms: dict[str, float] = {}

    def timed(fn, key: str | None = None):
        def run():
            out = fn()
            sync()
            return out

        wall = time_call(run, repeats=repeats, warmup=1)
        if key is not None:  # process CPU time: on a loaded shared machine it tracks the quiet-machine latency
            samples = []
            for _ in range(repeats):
                t0 = time.process_time()
                run()
                samples.append(time.process_time() - t0)
            cpu_ms[key] = statistics.median(samples) * 1e3
        return wall

    stages: dict[str, float] = {}
    with torch.no_grad():
        inputs = frames_to_inputs([frame], cfg, device)
        vf, vc = m.voxel_features(inputs)
        stages["voxel_vfe"] = timed(lambda: m.voxel_features(inputs), "voxel_vfe").median_ms
        sf, sc = m.sparse_features(vf, vc, 1)
        stages["sparse_conv"] = timed(lambda: m.sparse_features(vf, vc, 1), "sparse_conv").median_ms
        imgs = m.image_features(inputs)
        stages["image_backbone"] = timed(lambda: m.image_features(inputs), "image_backbone").median_ms
        fv, fc, fi = m.fuse(sf, sc, imgs, inputs.lidar2img, 1)
        stages["mme"] = timed(lambda: m.fuse(sf, sc, imgs, inputs.lidar2img, 1), "mme").median_ms
        bev = m.bev_features(fv, fc, 1)
        stages["bev"] = timed(lambda: m.bev_features(fv, fc, 1), "bev").median_ms

        def decode():
            logits, code = m.decoder(bev, fi, inputs.lidar2img)[-1]
            return decode_detections(logits[0], code[0], cfg.classes, cfg.post)

        stages["decoder"] = timed(decode, "decoder").median_ms
        e2e = timed(lambda: det(frame), "end_to_end")
    peak = torch.cuda.max_memory_allocated() / 2**20 if device == "cuda" else None
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "config": name,
        "device": device,
        "threads": torch.get_num_threads(),
        "points": int(len(frame.points)),
        "voxels": int(len(vf)),
        "encoder_tokens": int(len(sf)),
        "mme_tokens": int(len(fv)),
        "params_m": sum(p.numel() for p in m.parameters()) / 1e6,
        "stages_ms": stages,
        "cpu_time_ms": cpu_ms,
        "end_to_end_ms": e2e.median_ms,
        "end_to_end_min_ms": e2e.min_s * 1e3,
        "peak_rss_mb": rss / 1024.0,
        "rss_growth_mb": (rss - rss0) / 1024.0,
        "cuda_peak_mb": peak,
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", ""),
    }


def main(args: argparse.Namespace) -> int:
    import torch

    from perception.detection.config import CONFIGS
    from simval.bench.common import machine_info, print_table, write_json

    unknown = [c for c in args.configs if c not in CONFIGS]
    if unknown:
        raise SystemExit(f"unknown config(s) {unknown}; choose from {sorted(CONFIGS)}")
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() and not args.no_cuda else [])
    ctx = mp.get_context("spawn")
    results = []
    for device in devices:
        for name in args.configs:
            for threads in args.threads if device == "cpu" else [0]:
                with ctx.Pool(1) as pool:
                    results.append(pool.apply(_measure, (name, device, args.repeats, threads, args.seed)))
    # one column per (config, device, threads); rows are the measured quantities
    cols = ["quantity"] + [f"{r['config']} {r['device']} x{r['threads']}" for r in results]
    rows = [[f"{s} ms"] + [round(r["stages_ms"][s], 1) for r in results] for s in results[0]["stages_ms"]]
    rows += [
        ["sum of stages ms"] + [round(sum(r["stages_ms"].values()), 1) for r in results],
        ["end-to-end ms (median)"] + [round(r["end_to_end_ms"], 1) for r in results],
        ["end-to-end ms (min)"] + [round(r["end_to_end_min_ms"], 1) for r in results],
        ["end-to-end CPU-time ms"] + [round(r["cpu_time_ms"]["end_to_end"], 1) for r in results],
    ]
    rows += [[f"{s} CPU-time ms"] + [round(r["cpu_time_ms"][s], 1) for r in results] for s in results[0]["stages_ms"]]
    rows += [
        ["points / voxels"] + [f"{r['points']} / {r['voxels']}" for r in results],
        ["encoder / MME tokens"] + [f"{r['encoder_tokens']} / {r['mme_tokens']}" for r in results],
        ["parameters M"] + [round(r["params_m"], 2) for r in results],
        ["peak RSS MB"] + [round(r["peak_rss_mb"]) for r in results],
    ]
    if any(r["cuda_peak_mb"] is not None for r in results):
        rows.append(["CUDA peak MB"] + [r["cuda_peak_mb"] or "-" for r in results])
    print_table("UniMT detector latency (median of repeats)", cols, rows)
    scan = []
    if not args.no_scan:
        for threads in args.threads:
            scan += _scan_bench(args.repeats, threads)
        print_table(
            "Selective scan D=256 N=16 (median ms; reference forward only up to length 1024)",
            [
                "groups x length",
                "threads",
                "reference fwd",
                "C++ fwd",
                "C++ fwd+bwd",
                "speed-up fwd",
                "C++ fwd CPU-time",
            ],
            [
                [
                    f"{r['groups']} x {r['length']}",
                    r["threads"],
                    round(r.get("ref_fwd_ms", float("nan")), 1),
                    round(r["cpp_fwd_ms"], 1),
                    round(r["cpp_fwd_bwd_ms"], 1),
                    round(r.get("ref_fwd_ms", float("nan")) / r["cpp_fwd_ms"], 1),
                    round(r["cpp_fwd_cpu_time_ms"], 1),
                ]
                for r in scan
            ],
        )
    write_json(args.json, {"machine": machine_info(), "results": results, "selective_scan": scan})
    return 0
