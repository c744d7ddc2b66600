"""``simval bench effects``: UniMT under each sensor effect and severity, beside the clean sensors, on the same worlds.

Sequences are drawn from a suite (``hard`` by default) on a seed never used for training or selection, and each is
simulated once per variant: the clean sensors of the sequence, then one camera effect, LiDAR effect or camera-LiDAR
timing error at a time (``VARIANTS``: the default severity and a stronger one), then every effect at its default. The
world, the route and the sensor seed are those of the clean run, so the variants differ only by the effect (a paired
comparison). BEV / 3-D AP_R40 per class (strict IoU, moderate level, the wheelchair range) and the mAPs, their
change from clean, in one table and a PNG.

    simval bench effects --weights weights/unimt/wheelchair_cpu.pt --json out/effects.json --plot out/effects.png
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

NAME = "effects"
HELP = "UniMT mAP under each sensor effect and severity (camera, LiDAR, timing) beside the clean sensors"
TEST_SEED = 404  # training data used 101, validation 202, the test split 303


@dataclass(frozen=True)
class Variant:
    group: str  # camera | LiDAR | timing | all
    name: str
    severity: str  # "default ..." (the effect's default severity, one per effect) or what the stronger setting is
    apply: Callable  # SensorRigConfig -> SensorRigConfig


def _camera(**effects) -> Callable:
    def apply(rig):
        cam = rig.camera
        return replace(rig, camera=replace(cam, effects=replace(cam.effects, **effects)))

    return apply


def _lidar(**fields) -> Callable:
    return lambda rig: replace(rig, lidar=replace(rig.lidar, **fields))


def _timing(offset_s: float, jitter_s: float) -> Callable:
    from simval.sensors.rig import CameraTiming

    return lambda rig: replace(rig, camera_timing=CameraTiming(offset_s=offset_s, jitter_s=jitter_s))


def variants() -> list[Variant]:
    """Every effect at its default severity and at a stronger one, then all of them at their defaults."""
    from simval.sensors import image_effects as ie
    from simval.sensors import lidar_effects as le

    on = dict(enabled=True)
    out = [
        Variant("camera", "lens distortion", "default", _camera(distortion=ie.LensDistortion(**on))),
        Variant("camera", "motion blur", "default 10 ms", _camera(motion_blur=ie.MotionBlur(**on))),
        Variant("camera", "motion blur", "30 ms", _camera(motion_blur=ie.MotionBlur(exposure_s=0.03, **on))),
        Variant("camera", "rolling shutter", "default 30 us/row", _camera(rolling_shutter=ie.RollingShutter(**on))),
        Variant("camera", "shot noise", "default 16 e-/level", _camera(shot_noise=ie.ShotNoise(**on))),
        Variant("camera", "shot noise", "2 e-/level", _camera(shot_noise=ie.ShotNoise(gain=2.0, **on))),
        Variant("camera", "auto-exposure", "default", _camera(auto_exposure=ie.AutoExposure(**on))),
        Variant("camera", "JPEG", "default q80", _camera(jpeg=ie.JpegCompression(**on))),
        Variant("camera", "JPEG", "q20", _camera(jpeg=ie.JpegCompression(quality=20, **on))),
        Variant("LiDAR", "self-occlusion", "default", _lidar(self_occlusion=le.SelfOcclusion())),
        Variant("LiDAR", "beam divergence", "default 3 mrad", _lidar(divergence=le.BeamDivergence())),
        Variant(
            "LiDAR",
            "beam divergence",
            "6 mrad, mixed pixels",
            _lidar(divergence=le.BeamDivergence(divergence_mrad=6.0, mixed_pixels=True)),
        ),
        Variant("LiDAR", "rain", "default 10 mm/h", _lidar(weather=le.Weather())),
        Variant("LiDAR", "rain", "50 mm/h", _lidar(weather=le.Weather(rain_mm_h=50.0))),
        Variant("LiDAR", "fog", "200 m visibility", _lidar(weather=le.Weather(rain_mm_h=0.0, fog_visibility_m=200.0))),
        Variant("LiDAR", "glass", "default", _lidar(glass=le.GlassTransmission())),
        Variant("timing", "camera-LiDAR offset", "default -20 +- 5 ms", _timing(-0.02, 0.005)),
        Variant("timing", "camera-LiDAR offset", "-50 +- 10 ms", _timing(-0.05, 0.01)),
    ]
    defaults = default_variants(out)

    def every(rig):
        for v in defaults:
            rig = v.apply(rig)
        return rig

    return out + [Variant("all", "every effect", "defaults, timing -20 +- 5 ms", every)]


def default_variants(variants_: list[Variant]) -> list[Variant]:
    """The variants that switch one effect on at its default severity (one per effect)."""
    return [v for v in variants_ if v.severity.startswith("default")]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--weights", type=Path, default=Path("weights/unimt/wheelchair_cpu.pt"), metavar="PATH")
    parser.add_argument("--suite", default="hard", help="suite name or TOML path (default: hard)")
    parser.add_argument("--seed", type=int, default=TEST_SEED, help=f"suite seed (default {TEST_SEED}, held out)")
    parser.add_argument("--sequences", type=int, default=5, help="sequences drawn from the suite (default 5)")
    parser.add_argument("--frames", type=int, default=16, help="frames per sequence (default 16)")
    parser.add_argument("--only", nargs="+", default=None, metavar="NAME", help="only the variants of these names")
    parser.add_argument("--plot", type=Path, default=None, metavar="PNG", help="write the mAP bars here")
    parser.add_argument("--threads", type=int, default=1)


def run_variant(detector, specs, apply, lidar_only: bool, progress=None) -> tuple[list, list]:
    """(truths, detections) of every frame of ``specs`` with the sensors ``apply(spec.rig_config())``."""
    from simval.datasets.generate import sequence_frames
    from simval.detection_eval import AP_DECODING

    truths, dets = [], []
    for spec in specs:
        rig = spec.rig_config() if apply is None else apply(spec.rig_config())
        for frame, truth in sequence_frames(spec, rig):
            if lidar_only:
                frame = replace(frame, images=[], cameras=[])
            truths.append(truth)
            dets.append(detector.detect([frame], AP_DECODING)[0])
            if progress is not None:
                progress()
    return truths, dets


def plot(path: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    labels = [f"{r['name']} ({r['severity']})" if r["severity"] else r["name"] for r in rows]
    y = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(9, 0.32 * len(rows) + 1.2))
    ax.barh(y - 0.2, [r["bev_map"] for r in rows], 0.4, label="BEV mAP")
    ax.barh(y + 0.2, [r["3d_map"] for r in rows], 0.4, label="3-D mAP")
    ax.axvline(rows[0]["bev_map"], color="C0", lw=0.8, ls="--")
    ax.axvline(rows[0]["3d_map"], color="C1", lw=0.8, ls="--")
    ax.set_yticks(y, labels, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("AP_R40 (%), strict IoU, moderate")
    ax.grid(axis="x", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("UniMT under sensor effects (dashed: clean sensors, same worlds)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"wrote {path}")


def main(args) -> int:
    import torch
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from perception.detection.checkpoint import read_weights
    from perception.detection.detector import Detector
    from simval.bench.common import machine_info, print_table, write_json
    from simval.datasets.suites import draw_sequence, load_suite
    from simval.detection_eval import score, summary

    for name in ("sequences", "frames", "threads"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name}: must be >= 1, got {getattr(args, name)}")
    torch.set_num_threads(args.threads)
    suite = load_suite(args.suite)
    specs = [draw_sequence(suite, i, args.seed, args.frames) for i in range(args.sequences)]
    cfg, state, meta = read_weights(args.weights)
    det = Detector(cfg)
    det.model.load_state_dict(state)
    det.model.eval()
    chosen = variants()
    if args.only:
        known = sorted({v.name for v in chosen})
        unknown = [n for n in args.only if n not in known]
        if unknown:
            raise ValueError(f"--only: unknown variants {unknown} (known: {', '.join(known)})")
        chosen = [v for v in chosen if v.name in args.only]
    runs = [Variant("clean", "clean", "", None), *chosen]
    n_frames = args.sequences * args.frames
    rows: list[dict] = []
    columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn()]
    with Progress(*columns) as bar:
        task = bar.add_task("effects", total=n_frames * len(runs))
        for v in runs:
            bar.update(task, description=f"{v.name} {v.severity}".strip())
            truths, dets = run_variant(det, specs, v.apply, not cfg.use_camera, progress=lambda: bar.advance(task))
            s = summary(score(truths, dets, cfg.classes), cfg.classes)
            rows.append({"group": v.group, "name": v.name, "severity": v.severity, **s})
    clean = rows[0]
    for r in rows:
        r["bev_change"] = r["bev_map"] - clean["bev_map"]
        r["3d_change"] = r["3d_map"] - clean["3d_map"]
    names = [c.name.capitalize() for c in cfg.classes]
    table = [
        [r["group"], r["name"], r["severity"], *(r.get(f"{c}.bev_ap", float("nan")) for c in names),
         r["bev_map"], r["bev_change"], r["3d_map"], r["3d_change"]]
        for r in rows
    ]  # fmt: skip
    print_table(
        f"effects: {args.weights} on suite {suite.name}, seed {args.seed}, {args.sequences} x {args.frames} frames "
        "per variant (the same worlds)",
        ["group", "effect", "severity", *(f"{c} BEV" for c in names), "BEV mAP", "vs clean", "3-D mAP", "vs clean"],
        table,
        width=170,
    )
    if args.plot is not None:
        plot(args.plot, rows)
    write_json(
        args.json,
        {
            "benchmark": NAME,
            "weights": str(args.weights),
            "weights_step": meta.get("step"),
            "suite": suite.name,
            "seed": args.seed,
            "sequences": args.sequences,
            "frames_per_sequence": args.frames,
            "truth": {c: rows[0].get(f"{c}.num_gt") for c in names},
            "rows": rows,
            "machine": machine_info(),
        },
    )
    return 0
