"""Report figures (matplotlib, Agg): BEV snapshots with truth, detections, tracks and predicted trajectories;
precision-recall curves; minADE by horizon; the latency breakdown."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perception.core.boxes import bev_corners, transform_boxes
from simval.loop import FrameRecord, LoopResult
from simval.report.scores import RunScores

STAGES = ("sensors", "detect", "track", "predict", "plan")


def _figure(*args, **kwargs):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt, *plt.subplots(*args, **kwargs)


def _boxes(ax, boxes, **style) -> None:
    for c in bev_corners(boxes):
        ax.fill(c[:, 0], c[:, 1], fill=False, **style)


def snapshot_indices(result: LoopResult, count: int = 4) -> list[int]:
    """Evenly spread frames, preferring those whose sensor frame was kept."""
    kept = [i for i, r in enumerate(result.records) if r.frame is not None] or list(range(len(result.records)))
    if len(kept) <= count:
        return kept
    return [kept[int(round(j))] for j in np.linspace(0, len(kept) - 1, count)]


def draw_bev(ax, result: LoopResult, rec: FrameRecord, extent: float = 14.0) -> None:
    from matplotlib.patches import Circle

    x, y = rec.robot[0], rec.robot[1]
    ob = result.world.obstacles
    _boxes(
        ax,
        np.column_stack(
            [ob.boxes[:, :2], np.zeros(len(ob.boxes)), 2 * ob.boxes[:, 2:4], np.ones(len(ob.boxes)), ob.boxes[:, 4]]
        ),
        color="0.5",
        lw=1,
    )
    for cx, cy, r in ob.circles:
        ax.add_patch(Circle((cx, cy), r, color="0.6"))
    if rec.frame is not None and len(rec.frame.points):
        pts = rec.frame.points[:: max(1, len(rec.frame.points) // 4000), :3]
        w = pts @ rec.frame.ego_pose[:3, :3].T + rec.frame.ego_pose[:3, 3]
        ax.scatter(w[:, 0], w[:, 1], s=0.2, c="0.75", lw=0)
    _boxes(ax, rec.truth.boxes_world, color="tab:green", lw=1.5, label="truth")
    det = rec.output.detections
    if len(det):
        _boxes(ax, transform_boxes(det.boxes, rec.truth.ego_pose), color="tab:orange", lw=1, ls="--", label="detection")
    tr, pr = rec.output.tracks, rec.output.predictions
    _boxes(ax, tr.boxes, color="tab:blue", lw=1, label="track")
    for m in range(len(pr)):
        for k in np.argsort(pr.scores[m])[::-1][:3]:
            t = pr.trajs[m, k]
            ax.plot(t[:, 0], t[:, 1], color="tab:purple", alpha=float(0.25 + 0.75 * pr.scores[m, k]), lw=1)
    for b, tid in zip(tr.boxes, tr.track_ids, strict=True):
        if abs(b[0] - x) < extent and abs(b[1] - y) < extent:
            ax.text(b[0], b[1] + 0.6, str(int(tid)), fontsize=6, color="tab:blue", ha="center")
    path = np.array([r.robot[:2] for r in result.records[: rec.index + 1]])
    ax.plot(path[:, 0], path[:, 1], color="k", lw=1)
    ax.plot(rec.plan.rollout[:, 0], rec.plan.rollout[:, 1], color="tab:red", lw=1.5, label="plan")
    ax.add_patch(Circle((x, y), result.config.planner.robot_radius, color="k", fill=False))
    gx, gy = result.scenario.robot.goal
    ax.plot([gx], [gy], marker="*", color="tab:red", ms=10)
    ax.set_xlim(x - extent, x + extent)
    ax.set_ylim(y - extent, y + extent)
    ax.set_aspect("equal")
    ax.set_title(f"t = {rec.time:.1f} s", fontsize=9)
    ax.tick_params(labelsize=7)


def plot_bev_snapshots(result: LoopResult, path: Path, count: int = 4) -> Path:
    idx = snapshot_indices(result, count)
    cols = min(len(idx), 2)
    rows = int(np.ceil(len(idx) / cols))
    plt, fig, axes = _figure(rows, cols, figsize=(6 * cols, 6 * rows), squeeze=False)
    for ax, i in zip(axes.ravel(), idx, strict=False):
        draw_bev(ax, result, result.records[i])
    for ax in axes.ravel()[len(idx) :]:
        ax.axis("off")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    uniq = dict(zip(labels, handles, strict=True))
    fig.legend(uniq.values(), uniq.keys(), loc="lower center", ncol=len(uniq), fontsize=8)
    fig.suptitle(f"{result.scenario.name}: truth (green), detections (orange), tracks (blue), predictions (purple)")
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_pr_curves(scores: RunScores, path: Path) -> Path:
    plt, fig, ax = _figure(figsize=(5, 4))
    for name, (recall, precision) in scores.pr_curves.items():
        ax.plot(recall, precision, label=f"{name} (AP40 {scores.detection.get(f'AP.{name}', float('nan')):.1f})")
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.set_title("3D detection, moderate (41 recall points)")
    if scores.pr_curves:
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_ade_by_horizon(scores: RunScores, path: Path) -> Path:
    plt, fig, ax = _figure(figsize=(5, 4))
    for k, (sec, ade) in scores.ade_by_horizon.items():
        ax.plot(sec, ade, marker=".", label=f"minADE_{k}")
    ax.set_xlabel("horizon (s)")
    ax.set_ylabel("minADE (m)")
    ax.set_title("prediction error by horizon (matched tracks)")
    if scores.ade_by_horizon:
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_latency(scores: RunScores, path: Path) -> Path:
    plt, fig, ax = _figure(figsize=(6, 3))
    med = [scores.latency.get(f"{s}_ms", 0.0) for s in STAGES]
    p90 = [scores.latency.get(f"{s}_p90_ms", 0.0) for s in STAGES]
    y = np.arange(len(STAGES))
    ax.barh(y, p90, color="0.85", label="90th percentile")
    ax.barh(y, med, color="tab:blue", label="median")
    ax.set_yticks(y, STAGES)
    ax.set_xlabel("ms per frame")
    ax.set_title("latency per stage")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return path
