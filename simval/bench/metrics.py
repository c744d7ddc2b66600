"""``simval bench metrics``: how long the scoring harness takes on the sizes the project scores.

- Detection AP: a seeded synthetic set of ``--frames`` frames with ``--boxes`` truth boxes per class per frame
  (Pedestrian / Car / Cyclist sizes, 10 % missed, 20 % false positives, noisy boxes), the whole
  ``evaluate_detection`` (3 classes x BEV and 3D x 3 difficulties, plus 4 centre-distance thresholds). Beside it the
  readable per-frame matching (``reference_match``) on a slice of the frames, scaled to the full set, as the baseline
  of the speed-up; for context, a common Python KITTI evaluator is quoted at about 70 s for 300 boxes on a CPU.
- Tracking: AB3DMOT's KITTI evaluation (``evaluate_kitti_tracking``, three classes, ~40 score thresholds each) of
  AB3DMOT's own tracks on KITTI val (``../shared/data/kitti_tracking/ab3dmot_reference_output``), and CLEAR MOT /
  IDF1 / HOTA of the same tracks.

All timings are medians of ``--repeats`` runs after one warm-up, on one thread.
"""

from __future__ import annotations

import time

import numpy as np

NAME = "metrics"
HELP = "timing of detection AP (5,000 frames x 20 boxes per class) and KITTI val tracking metrics"
PYTHON_KITTI_EVAL_S_PER_300_BOXES = 70.0  # s, context figure quoted for a common Python KITTI evaluator (CPU)
_SIZES = np.array([[0.8, 0.6, 1.7], [4.2, 1.8, 1.5], [1.8, 0.6, 1.7]])  # l, w, h per ObjectClass index


def add_arguments(parser) -> None:
    parser.add_argument("--frames", type=int, default=5000, help="frames of the synthetic detection set")
    parser.add_argument("--boxes", type=int, default=20, help="truth boxes per class per frame")
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats (median reported)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--reference-frames", type=int, default=50, help="frames given to the per-frame reference")
    parser.add_argument("--skip-tracking", action="store_true", help="only the detection timing")


def synthetic_detection_set(n_frames: int, per_class: int, rng: np.random.Generator):
    """A DetectionSet with ``per_class`` truth boxes of each class per frame and noisy, partly wrong detections."""
    from simval.metrics.detection import DetectionSet

    n = n_frames * per_class * 3
    frame = np.repeat(np.arange(n_frames), per_class * 3)
    label = np.tile(np.repeat(np.arange(3), per_class), n_frames)
    boxes = np.zeros((n, 7))
    boxes[:, 0] = rng.uniform(0, 60, n)
    boxes[:, 1] = rng.uniform(-30, 30, n)
    boxes[:, 2] = 0.8
    boxes[:, 3:6] = _SIZES[label]
    boxes[:, 6] = rng.uniform(-np.pi, np.pi, n)
    det = boxes.copy()
    det[:, :2] += rng.normal(0, 0.15, (n, 2))
    det[:, 6] += rng.normal(0, 0.05, n)
    found = rng.random(n) > 0.1
    false = rng.random(n) < 0.2
    det_boxes = np.r_[det[found], boxes[false] + [3.0, 3.0, 0, 0, 0, 0, 0]]
    det_frame = np.r_[frame[found], frame[false]]
    det_label = np.r_[label[found], label[false]]
    return DetectionSet(
        gt_frame=frame,
        gt_boxes=boxes,
        gt_labels=label,
        gt_num_points=rng.integers(0, 200, n),
        gt_occlusion=rng.integers(0, 3, n),
        gt_dontcare=np.zeros(n, bool),
        det_frame=det_frame,
        det_boxes=det_boxes,
        det_labels=det_label,
        det_scores=rng.random(len(det_boxes)),
    )


def _time(fn, repeats: int):
    from simval.bench.common import time_call

    return time_call(fn, repeats=repeats, warmup=1)


def time_detection(args) -> tuple[list, dict, float, float]:
    """``evaluate_detection`` on the synthetic set, beside the per-frame reference matching on a slice (scaled).
    -> (table rows, JSON figures, reference seconds scaled to the full set, median seconds)."""
    from simval.metrics.detection import evaluate_detection, match_detections, reference_match

    rng = np.random.default_rng(args.seed)
    data = synthetic_detection_set(args.frames, args.boxes, rng)
    n_gt, n_det = len(data.gt_boxes), len(data.det_boxes)
    det_t = _time(lambda: evaluate_detection(data), args.repeats)
    cpu0 = time.process_time()
    result = evaluate_detection(data)
    det_cpu_s = time.process_time() - cpu0  # CPU time of one run: less sensitive to other load on the machine

    # baseline: the per-frame reference matching (one class, one metric) on a slice, scaled to all frames and the
    # 3 x 2 x 3 + 3 x 4 matchings evaluate_detection performs
    nf = min(args.reference_frames, args.frames)
    g = (data.gt_frame < nf) & (data.gt_labels == 1)
    d = (data.det_frame < nf) & (data.det_labels == 1)
    ign = np.zeros(int(g.sum()), bool)
    sl = (data.gt_frame[g], data.gt_boxes[g], ign, data.det_frame[d], data.det_boxes[d], data.det_scores[d], 0.7)
    t0 = time.perf_counter()
    ref = reference_match(*sl, "3d")
    ref_s = time.perf_counter() - t0
    fast = match_detections(*sl, "3d")
    if not (np.array_equal(ref[0], fast[0]) and np.array_equal(ref[1], fast[1])):
        raise RuntimeError("vectorised matching differs from the per-frame reference")
    ref_full_s = ref_s * (args.frames / nf) * 3 * (2 * 3 + 4)

    rows = [
        [
            "detection AP (evaluate_detection)",
            f"{args.frames} frames, {n_gt} truth, {n_det} det",
            det_t.median_s,
            det_t.min_s,
            det_t.max_s,
        ],
        ["detection AP, CPU time of one run", "same", det_cpu_s, float("nan"), float("nan")],
        [
            "baseline: per-frame reference matching",
            f"{nf} frames x1 class, scaled",
            ref_full_s,
            float("nan"),
            float("nan"),
        ],
    ]
    figures = {
        "frames": args.frames,
        "truth_boxes": n_gt,
        "detections": n_det,
        "median_s": det_t.median_s,
        "min_s": det_t.min_s,
        "max_s": det_t.max_s,
        "repeats": det_t.repeats,
        "cpu_s_one_run": det_cpu_s,
        "reference_scaled_s": ref_full_s,
        "speedup_vs_reference": ref_full_s / det_t.median_s,
        "context_python_kitti_eval_s_per_300_boxes": PYTHON_KITTI_EVAL_S_PER_300_BOXES,
        "car_ap40_3d_moderate": result.ap("Car", "3d", "moderate"),
    }
    return rows, figures, ref_full_s, det_t.median_s


def time_tracking(kt, tracks, repeats: int) -> tuple[list, dict]:
    """AB3DMOT's KITTI evaluation of its own val tracks, and CLEAR MOT / IDF1 / HOTA of them. -> (rows, figures)."""
    from perception.data.kitti_format import read_seqmap, read_tracking_labels
    from simval.metrics.kitti_eval import (
        KITTI_MOT_CLASSES,
        evaluate_kitti_tracking,
        identity_metrics,
        kitti_mot_sequence,
    )

    args_t = (kt / "label_02", tracks, kt / "evaluate_tracking.seqmap.val", 0.25)
    trk_t = _time(lambda: evaluate_kitti_tracking(*args_t), repeats)
    cpu0 = time.process_time()
    report = evaluate_kitti_tracking(*args_t)
    trk_cpu_s = time.process_time() - cpu0
    rows = [
        ["tracking: AB3DMOT eval (3 classes)", "KITTI val, 11 seqs", trk_t.median_s, trk_t.min_s, trk_t.max_s],
        ["tracking: AB3DMOT eval, CPU time of one run", "same", trk_cpu_s, float("nan"), float("nan")],
    ]
    seqs = read_seqmap(kt / "evaluate_tracking.seqmap.val")
    gts = {n: read_tracking_labels(kt / "label_02" / f"{n}.txt") for n, _ in seqs}
    trks = {n: read_tracking_labels(tracks / f"{n}.txt") for n, _ in seqs}

    def ident():
        for cls in KITTI_MOT_CLASSES:
            prepared = [kitti_mot_sequence(gts[n], trks[n], cls, nf) for n, nf in seqs]
            identity_metrics(prepared, 0.25, report.per_class[cls].best.threshold)

    id_t = _time(ident, repeats)
    rows.append(["tracking: CLEAR MOT + IDF1 + HOTA", "KITTI val, 3 classes", id_t.median_s, id_t.min_s, id_t.max_s])
    figures = {
        "ab3dmot_eval_median_s": trk_t.median_s,
        "ab3dmot_eval_cpu_s_one_run": trk_cpu_s,
        "identity_hota_median_s": id_t.median_s,
        "repeats": trk_t.repeats,
        "samota": {c: r.samota for c, r in report.per_class.items()},
        "mota": {c: r.best.mota for c, r in report.per_class.items()},
    }
    return rows, figures


def main(args) -> int:
    import torch

    from simval.bench.common import machine_info, print_table, write_json
    from simval.paths import shared_data_dir

    torch.set_num_threads(1)
    rows, detection, ref_full_s, det_median_s = time_detection(args)
    payload = {"machine": machine_info(), "detection": detection}
    kt = shared_data_dir() / "kitti_tracking"
    tracks = kt / "ab3dmot_reference_output" / "tracks_pointrcnn_val_H1"
    if args.skip_tracking:
        pass
    elif tracks.is_dir():
        tracking_rows, payload["tracking"] = time_tracking(kt, tracks, args.repeats)
        rows += tracking_rows
    else:
        print(f"{tracks} not found: tracking timing skipped")
    print_table(
        "Scoring harness (median of repeats, 1 thread)", ["task", "size", "median s", "min s", "max s"], rows, 140
    )
    print(
        f"detection: {ref_full_s / det_median_s:.0f}x faster than the per-frame reference (scaled); "
        f"context: a common Python KITTI evaluator takes ~{PYTHON_KITTI_EVAL_S_PER_300_BOXES:.0f} s for 300 boxes"
    )
    write_json(args.json, payload)
    return 0
