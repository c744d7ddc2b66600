"""``simval bench miscalibration``: UniMT under camera-LiDAR extrinsic errors on the held-out split.

The paper claims projection-based fusion stays robust when the calibration is off. Here the detector is given a
wrong camera-from-LiDAR transform while the images and points stay the true ones: for each frame an error
``[R | t]`` in the camera frame, rotation about a random axis by 0 / 0.5 / 1 / 2 / 3 degrees, or translation in a
random direction by 0 / 2 / 5 / 10 cm (one sweep at a time, the other at zero). Axes and directions are drawn once
per frame from ``--seed`` and shared by every setting and model, so the settings differ only by the magnitude (a
paired comparison). BEV / 3-D AP_R40 per class and the mAPs of each model at each setting, the drop from its clean
figure, and a PNG.

A LiDAR-only model (``--weights ... runs/unimt/lidar_s0/best.pt``) is the control: it never reads the calibration,
so its drop must be exactly zero (checked). Camera-LiDAR time offsets need the camera rendered at another instant than
the sweep, so they are measured on freshly simulated frames by ``simval bench effects`` (its timing variants), not on
the recorded test split here.

    simval bench miscalibration --weights weights/unimt/wheelchair_cpu.pt --data data/detection/test \\
        --json out/miscalibration.json --plot out/miscalibration.png
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

NAME = "miscalibration"
HELP = "UniMT mAP under injected camera-LiDAR extrinsic errors (rotation, translation), LiDAR-only as the control"
ROTATIONS_DEG = (0.0, 0.5, 1.0, 2.0, 3.0)
TRANSLATIONS_CM = (0.0, 2.0, 5.0, 10.0)
GOAL = {"rotation_deg": 1.0, "translation_cm": 5.0, "max_drop": 5.0}  # the robustness goal (mAP points)


@dataclass(frozen=True)
class Setting:
    rotation_deg: float = 0.0
    translation_cm: float = 0.0

    @property
    def name(self) -> str:
        if self.rotation_deg == 0 and self.translation_cm == 0:
            return "clean"
        if self.translation_cm == 0:
            return f"rot {self.rotation_deg:g} deg"
        if self.rotation_deg == 0:
            return f"trans {self.translation_cm:g} cm"
        return f"rot {self.rotation_deg:g} deg + trans {self.translation_cm:g} cm"


def settings(rotations=ROTATIONS_DEG, translations=TRANSLATIONS_CM) -> list[Setting]:
    """The clean setting, then each rotation, then each translation (one sweep at a time)."""
    out = [Setting()]
    out += [Setting(rotation_deg=r) for r in rotations if r != 0]
    out += [Setting(translation_cm=t) for t in translations if t != 0]
    return out


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` (rad) about the unit ``axis`` (Rodrigues)."""
    x, y, z = axis / np.linalg.norm(axis)
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def error_transform(setting: Setting, axis: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """(4, 4) camera-frame error of ``setting`` along the frame's drawn ``axis`` / ``direction`` (unit vectors)."""
    E = np.eye(4)
    E[:3, :3] = axis_angle(axis, np.deg2rad(setting.rotation_deg))
    E[:3, 3] = direction / np.linalg.norm(direction) * setting.translation_cm / 100.0
    return E


def perturbed(frame, E: np.ndarray):
    """``frame`` with every camera's lidar2cam replaced by ``E @ lidar2cam`` (images and points untouched)."""
    cams = [dataclasses.replace(c, lidar2cam=E @ c.lidar2cam) for c in frame.cameras]
    return dataclasses.replace(frame, cameras=cams)


def frame_errors(num_frames: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3) rotation axes and (F, 3) translation directions, unit vectors uniform on the sphere."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(num_frames, 3))
    d = rng.normal(size=(num_frames, 3))
    return a / np.linalg.norm(a, axis=1, keepdims=True), d / np.linalg.norm(d, axis=1, keepdims=True)


def detect_under(detector, frames, setting: Setting, axes, directions, use_camera: bool, progress=None):
    """(truths, detections) of every frame with the ``setting``'s error applied to its calibration."""
    from simval.detection_eval import detect_frames

    def prepare(k, frame):
        return perturbed(frame, error_transform(setting, axes[k], directions[k]))

    return detect_frames(detector, frames, lidar_only=not use_camera, progress=progress, prepare=prepare)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--weights",
        type=Path,
        nargs="+",
        default=[Path("weights/unimt/wheelchair_cpu.pt")],
        metavar="PATH",
        help="UniMT weights (a LiDAR-only one is the control)",
    )
    parser.add_argument("--data", type=Path, nargs="+", default=[Path("data/detection/test")], metavar="DIR")
    parser.add_argument("--stride", type=int, default=2, metavar="K", help="every K-th frame (default 2)")
    parser.add_argument("--rotations", type=float, nargs="+", default=list(ROTATIONS_DEG), metavar="DEG")
    parser.add_argument("--translations", type=float, nargs="+", default=list(TRANSLATIONS_CM), metavar="CM")
    parser.add_argument("--seed", type=int, default=0, help="draws of the error axes and directions")
    parser.add_argument("--plot", type=Path, default=None, metavar="PNG", help="write the mAP curves here")
    parser.add_argument("--threads", type=int, default=1)


def plot(path: Path, table: dict, sets: list[Setting]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for (name, rows), colour in zip(table.items(), plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False):
        for metric, style in (("bev_map", "-"), ("3d_map", "--")):
            clean = rows["clean"][metric]
            rot = [(0.0, clean)] + [(s.rotation_deg, rows[s.name][metric]) for s in sets if s.rotation_deg > 0]
            tr = [(0.0, clean)] + [(s.translation_cm, rows[s.name][metric]) for s in sets if s.translation_cm > 0]
            label = f"{name}, {'BEV' if metric == 'bev_map' else '3-D'} mAP"
            axes[0].plot(*zip(*rot, strict=True), style, marker="o", color=colour, label=label)
            axes[1].plot(*zip(*tr, strict=True), style, marker="o", color=colour, label=label)
    axes[0].set_ylim(bottom=0)
    axes[0].set_xlabel("rotation error (deg)")
    axes[1].set_xlabel("translation error (cm)")
    axes[0].set_ylabel("mAP_R40 (%)")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("UniMT under camera-LiDAR extrinsic errors (held-out split)")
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
    from simval.detection_eval import EvalFrames, open_runs, score, summary

    if args.stride < 1:
        raise ValueError(f"--stride: must be >= 1, got {args.stride}")
    torch.set_num_threads(args.threads)
    frames = EvalFrames(open_runs(args.data), args.stride)
    num_frames = sum(1 for _ in frames.items())
    axes, directions = frame_errors(num_frames, args.seed)
    sets = settings(tuple(args.rotations), tuple(args.translations))
    table: dict[str, dict] = {}
    controls = []
    columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn()]
    with Progress(*columns) as bar:
        for path in args.weights:
            cfg, state, _ = read_weights(path)
            det = Detector(cfg)
            det.model.load_state_dict(state)
            det.model.eval()
            label = f"{path} ({'LiDAR-only' if not cfg.use_camera else 'fusion'})"
            if not cfg.use_camera:
                controls.append(label)
            rows = {}
            for s in sets:
                task = bar.add_task(f"{path.name}: {s.name}", total=num_frames)
                truths, dets = detect_under(
                    det, frames, s, axes, directions, cfg.use_camera, progress=lambda t=task: bar.advance(t)
                )
                rows[s.name] = summary(score(truths, dets, cfg.classes), cfg.classes)
            table[label] = rows
    out_rows = []
    for label, rows in table.items():
        clean = rows["clean"]["bev_map"]
        for s in sets:
            r = rows[s.name]
            per_class = "  ".join(f"{k.split('.')[0][:3]} {v:.1f}" for k, v in r.items() if k.endswith(".bev_ap"))
            out_rows.append((label, s.name, r["bev_map"], r["3d_map"], r["bev_map"] - clean, per_class))
    print_table(
        f"BEV / 3-D mAP_R40 (%) under extrinsic errors, {num_frames} held-out frames (stride {args.stride}), "
        f"axes and directions seeded {args.seed}",
        ["model", "error", "BEV mAP", "3-D mAP", "BEV drop", "BEV AP per class"],
        out_rows,
        width=160,
    )
    goal_setting = Setting(GOAL["rotation_deg"], GOAL["translation_cm"]).name
    for label in controls:
        drops = [abs(table[label][s.name]["bev_map"] - table[label]["clean"]["bev_map"]) for s in sets]
        print(f"control {label}: largest drop {max(drops):.4f} (must be 0: it never reads the calibration)")
        if max(drops) > 1e-9:
            raise RuntimeError(f"{label}: the LiDAR-only control changed under calibration errors")
    print(
        f"goal: at {GOAL['rotation_deg']:g} deg and at {GOAL['translation_cm']:g} cm the BEV mAP drops by at most "
        f"{GOAL['max_drop']:g} points (measured one error at a time; {goal_setting!r} combined is not run)"
    )
    if args.plot is not None:
        plot(args.plot, table, sets)
    write_json(
        args.json,
        {
            "benchmark": NAME,
            "machine": machine_info(),
            "frames": num_frames,
            "stride": args.stride,
            "seed": args.seed,
            "settings": [dataclasses.asdict(s) | {"name": s.name} for s in sets],
            "results": table,
            "controls": controls,
            "not_measured": "camera-LiDAR time offsets: measured by simval bench effects (timing variants)",
        },
    )
    return 0
