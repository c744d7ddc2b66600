"""``simval score --truth DIR --pred DIR [--json PATH]``: score KITTI-format predictions against KITTI-format truth.

The format is detected from the truth files:

- object labels (``label_2``, one file per frame, 15 columns; predictions with a 16th score column): KITTI-style
  AP11 / AP_R40 in BEV and 3D per class and difficulty (KITTI's levels from 2D height, occlusion and truncation),
  by default with the KITTI devkit's rules (OpenPCDet's ``kitti_object_eval_python``; ``--sampling exact``: the
  project's greedy matching and exact recall sampling), and centre-distance AP;
- tracking labels (``label_02``, one file per sequence, 17 columns; tracker output with an 18th score column):
  AB3DMOT's sAMOTA / AMOTA / AMOTP with its best-threshold CLEAR MOT, plus IDF1 and HOTA of the tracks kept at
  that threshold (no ignore rules: every truth box of the class counts).

Every prediction file needs a truth file of the same name. A truth frame or sequence without a prediction file is
scored as having no predictions, with one warning line on stderr giving how many are missing; a prediction folder
without any ``.txt`` file is an error (exit 2): it is a wrong path or a run that wrote nothing far more often than a
tracker that saw nothing, and scoring it would print a table of zeros (prediction files that are all empty get a
warning line). Tracker output without a score column (17
columns, e.g. the truth itself) scores every box alike, as the KITTI devkit does (one operating point, so sAMOTA =
MOTA at full recall), with a warning. A class without truth is n/a (NaN in the JSON, "n/a" in the table) and left
out of the overall means.

``--trajectories NPZ`` adds trajectory-prediction scores (minADE_K / minFDE_K / miss rate) from arrays
``trajs (M, K, T, 2)``, ``scores (M, K)``, ``gt (M, T, 2)``, ``labels (M,)`` and optionally ``dt``.
"""

from __future__ import annotations

import sys
from pathlib import Path

STRICT, LOOSE = "strict", "loose"
DEVKIT, EXACT = "devkit", "exact"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "score",
        help="score KITTI-format detections or tracks against KITTI-format truth",
        description="Score KITTI-format predictions against KITTI-format truth. Per-frame object label folders "
        "(label_2, predictions with a score column) give KITTI-style AP11 / AP_R40 (BEV, 3D) and centre-distance AP; "
        "per-sequence tracking folders (label_02, tracker output with a score column) give AB3DMOT's sAMOTA / AMOTA / "
        "MOTA table, IDF1 and HOTA.",
    )
    p.add_argument("--truth", type=Path, required=True, metavar="DIR", help="truth folder (label_2 or label_02)")
    p.add_argument("--pred", type=Path, required=True, metavar="DIR", help="prediction folder, same file names")
    p.add_argument("--json", type=Path, default=None, metavar="PATH", help="also write the scores as JSON")
    p.add_argument(
        "--iou",
        choices=(STRICT, LOOSE),
        default=STRICT,
        help="detection IoU thresholds: strict Car 0.7 / Ped 0.5 / Cyc 0.5, loose 0.5 / 0.25 / 0.25",
    )
    p.add_argument(
        "--sampling",
        choices=(DEVKIT, EXACT),
        default=DEVKIT,
        help="detection AP rules: devkit (default) = the KITTI devkit as OpenPCDet's kitti_object_eval_python "
        "(truth-order matching per score threshold, its 41 thresholds, IoU > t, no DontCare in BEV / 3D); exact = the "
        "project's (greedy by score, exact 41-point recall sampling, IoU >= t, DontCare areas ignored)",
    )
    p.add_argument("--max-distance", type=float, default=None, metavar="M", help="score objects within M metres")
    p.add_argument(
        "--track-iou",
        type=float,
        default=None,
        metavar="T",
        help="tracking IoU threshold (default 0.25 with --iou-mode 3d, 0.5 with 2d)",
    )
    p.add_argument(
        "--iou-mode",
        choices=("3d", "2d"),
        default="3d",
        help="tracking overlap: 3d boxes (AB3DMOT, default) or 2d image boxes (the official KITTI 2-D tracking "
        "benchmark, IoU 0.5)",
    )
    p.add_argument("--seqmap", type=Path, default=None, help="KITTI sequence map (default: all truth sequences)")
    p.add_argument(
        "--stable-means",
        action="store_true",
        help="tracking: per-track mean scores computed once, not re-averaged every pass as AB3DMOT's evaluate.py "
        "(whose rounding can drop a whole track at its own threshold; docs/metrics.md)",
    )
    p.add_argument("--trajectories", type=Path, default=None, metavar="NPZ", help="trajectory predictions to score")
    p.set_defaults(func=main)


def _label_files(folder: Path, what: str) -> dict[str, Path]:
    if not folder.is_dir():
        raise FileNotFoundError(f"{what} folder {folder} does not exist")
    return {p.stem: p for p in sorted(folder.glob("*.txt"))}


def _columns(path: Path) -> int:
    for line in path.read_text().splitlines():
        if line.strip():
            return len(line.split())
    return 0


def _pair_files(truth: Path, pred: Path) -> tuple[dict[str, Path], dict[str, Path]]:
    t, p = _label_files(truth, "truth"), _label_files(pred, "prediction")
    if not t:
        raise ValueError(f"truth folder {truth} has no .txt label files")
    if not p:
        raise ValueError(f"prediction folder {pred} has no .txt files (nothing to score; wrong folder?)")
    extra = sorted(set(p) - set(t))
    if extra:
        raise ValueError(f"{pred / (extra[0] + '.txt')}: no truth file {extra[0]}.txt in {truth} (frame ids differ)")
    return t, p


def warn(message: str) -> None:
    """One warning line on stderr, in the form of the command line's errors."""
    print(f"simval score: warning: {message}", file=sys.stderr)


def _warn_missing(missing: list[str], total: int, what: str, pred: Path) -> None:
    if not missing:
        return
    names = ", ".join(missing[:5]) + (", ..." if len(missing) > 5 else "")
    warn(f"{len(missing)} of {total} {what} have no prediction file in {pred}, scored as no predictions: {names}")


def score_detection(
    truth: Path, pred: Path, loose: bool = False, max_distance: float | None = None, sampling: str = DEVKIT
):
    """DetectionResult of per-frame KITTI object label folders, on KITTI's levels (2-D height, occlusion,
    truncation). ``sampling``: 'devkit' (default) = the KITTI devkit's rules (``DEVKIT_RULES``), 'exact' = the
    project's (``PROJECT_RULES``: greedy by score, exact 41-point recall sampling, DontCare areas)."""
    from perception.data.kitti_format import read_object_labels
    from simval.metrics.detection import (
        DEVKIT_RULES,
        LOOSE_IOU,
        PROJECT_RULES,
        STRICT_IOU,
        RangeFilter,
        evaluate_detection,
    )
    from simval.metrics.kitti_eval import KITTI_DIFFICULTIES, kitti_detection_set

    t_files, p_files = _pair_files(truth, pred)
    _warn_missing([k for k in t_files if k not in p_files], len(t_files), "frames", pred)
    gts = [read_object_labels(t_files[k]) for k in t_files]
    empty = gts[0].select(slice(0, 0)) if gts else None
    preds = [read_object_labels(p_files[k]) if k in p_files else empty for k in t_files]
    if not any(len(d) for d in preds):
        warn(f"the prediction files in {pred} hold no detections at all")
    data = kitti_detection_set(gts, preds)
    rng = None if max_distance is None else RangeFilter(max_distance=max_distance)
    if sampling not in (DEVKIT, EXACT):
        raise ValueError(f"sampling must be {DEVKIT!r} or {EXACT!r}, got {sampling!r}")
    return evaluate_detection(
        data,
        LOOSE_IOU if loose else STRICT_IOU,
        difficulties=KITTI_DIFFICULTIES,
        range_filter=rng,
        rules=DEVKIT_RULES if sampling == DEVKIT else PROJECT_RULES,
    )


def score_tracking(
    truth: Path,
    pred: Path,
    iou_threshold: float = 0.25,
    seqmap: Path | None = None,
    stable_means: bool = False,
    iou_mode: str = "3d",
) -> dict:
    """AB3DMOT report, CLEAR MOT / IDF1 and HOTA per class of KITTI tracking folders (``stable_means``: see
    ``simval.metrics.tracking.evaluate_amota``; ``iou_mode``: '3d' boxes or '2d' image boxes). Classes without truth
    are n/a (NaN)."""
    import numpy as np

    from perception.data.kitti_format import read_seqmap, read_tracking_labels
    from simval.metrics.kitti_eval import (
        KITTI_MOT_CLASSES,
        evaluate_kitti_labels,
        identity_metrics,
        kitti_mot_sequence,
    )

    t_files, p_files = _pair_files(truth, pred)
    gts = {}
    if seqmap is not None:
        seqs = read_seqmap(seqmap)
        for name, _ in seqs:
            if name not in t_files:
                raise FileNotFoundError(f"{truth / (name + '.txt')}: truth of sequence {name} of {seqmap} is missing")
            gts[name] = read_tracking_labels(t_files[name])
    else:
        seqs = []
        for name, path in t_files.items():
            gts[name] = read_tracking_labels(path)
            frames = gts[name].frame
            seqs.append((name, int(frames.max()) + 1 if len(frames) else 0))
    missing = [n for n, _ in seqs if n not in p_files]
    _warn_missing(missing, len(seqs), "sequences", pred)
    trks = {}
    for name, _ in seqs:
        trks[name] = read_tracking_labels(p_files[name]) if name in p_files else gts[name].select(slice(0, 0))
    if not any(len(t) for t in trks.values()):
        warn(f"the prediction files in {pred} hold no tracks at all")
    unscored = [n for n, t in trks.items() if len(t) and np.isnan(t.score).all()]
    if unscored:
        warn(
            f"{len(unscored)} of {len(seqs)} prediction files have no score column (17 columns, e.g. "
            f"{pred / (unscored[0] + '.txt')}): every box scored alike, one operating point (sAMOTA = MOTA at full "
            "recall)"
        )
    report = evaluate_kitti_labels(gts, trks, seqs, iou_threshold, stable_means=stable_means, iou_mode=iou_mode)
    out = report.as_dict()
    out["iou_mode"], out["iou_threshold"] = iou_mode, iou_threshold
    for cls in KITTI_MOT_CLASSES:
        sequences = [kitti_mot_sequence(gts[n], trks[n], cls, nf, iou_mode) for n, nf in seqs]
        best = report.per_class[cls].best.threshold  # the tracks the best MOTA was computed on
        counts, h = identity_metrics(sequences, iou_threshold, min_track_score=best, iou_mode=iou_mode)
        c, hd = counts.as_dict(), h.as_dict()
        if counts.num_objects == 0:  # no truth of the class (without ignore rules): n/a, as its AB3DMOT figures
            c |= {k: float("nan") for k in ("mota", "motp", "recall", "precision", "idf1", "idp", "idr")}
            hd = {k: float("nan") for k in hd}
        out["per_class"][cls]["clear_mot"] = c
        out["per_class"][cls]["hota"] = hd
    classes = [cls for cls in KITTI_MOT_CLASSES if not np.isnan(out["per_class"][cls]["hota"]["hota"])]
    for k in ("idf1", "hota"):  # means over the classes with truth, as the AB3DMOT columns
        part = "clear_mot" if k == "idf1" else "hota"
        vals = [out["per_class"][cls][part][k] for cls in classes]
        out["overall"][k] = float(np.mean(vals)) if vals else float("nan")
    return out


def score_trajectories(path: Path) -> dict:
    """Prediction scores (ground-truth input mode) of an NPZ file, via ``simval.metrics.prediction``."""
    import numpy as np

    from simval.metrics.prediction import PredictionEvaluator

    if not path.is_file():
        raise FileNotFoundError(f"trajectory file {path} does not exist")
    with np.load(path) as z:
        missing = [k for k in ("trajs", "scores", "gt", "labels") if k not in z]
        if missing:
            raise ValueError(f"{path}: missing arrays {', '.join(missing)} (need trajs, scores, gt, labels)")
        ev = PredictionEvaluator()
        ev.add(z["trajs"], z["scores"], z["gt"], z["labels"], dt=float(z["dt"]) if "dt" in z else 0.1)
    return ev.result().to_dict()


def _print_detection(result) -> None:
    from simval.bench.common import print_table

    rows = []
    for cls, modes in result.iou.items():
        for mode, diffs in modes.items():
            rows.append(
                [cls, mode]
                + [100 * diffs[d].ap40 for d in diffs]
                + [100 * diffs[d].ap11 for d in diffs]
                + [diffs[d].num_gt for d in diffs]
            )
    names = list(next(iter(next(iter(result.iou.values())).values())))
    cols = ["class", "IoU"] + [f"AP40 {d}" for d in names] + [f"AP11 {d}" for d in names] + [f"GT {d}" for d in names]
    thr = ", ".join(f"{c} {t}" for c, t in result.as_dict()["iou_thresholds"].items())
    print_table(f"Detection AP (IoU {thr}; {result.rules})", cols, rows, width=160)
    print("levels: " + "; ".join(result.levels))
    dists = [a.distance for a in next(iter(result.centre.values()))]
    rows = [[cls] + [100 * a.ap for a in aps] for cls, aps in result.centre.items()]
    print_table(
        f"Centre-distance AP (mAP {100 * result.centre_map:.2f})", ["class"] + [f"{d:g} m" for d in dists], rows
    )


def _print_tracking(out: dict, iou: float, iou_mode: str = "3d") -> None:
    from simval.bench.common import print_table

    rows = []
    for cls, r in out["per_class"].items():
        c, h = r["clear_mot"], r["hota"]
        rows.append(
            [cls, 100 * r["samota"], 100 * r["amota"], 100 * r["amotp"], 100 * r["mota"], 100 * r["motp"]]
            + [r["id_switches"], r["fragmentations"], r["fp"], r["fn"], 100 * c["idf1"], 100 * h["hota"]]
            + [100 * h["deta"], 100 * h["assa"]]
        )
    o = out["overall"]
    rows.append(["overall", 100 * o["samota"], 100 * o["amota"], 100 * o["amotp"], 100 * o["mota"], 100 * o["motp"]])
    rows[-1] += [o["id_switches"], o["fragmentations"], o["fp"], o["fn"], 100 * o["idf1"], 100 * o["hota"], "", ""]
    cols = ["class", "sAMOTA", "AMOTA", "AMOTP", "MOTA", "MOTP", "IDS", "FRAG", "FP", "FN", "IDF1", "HOTA"]
    print_table(f"Tracking ({iou_mode.upper()} IoU {iou:g})", cols + ["DetA", "AssA"], rows, width=160)
    if len(o["classes"]) < len(out["per_class"]):
        print(f"n/a: no truth of the class; overall = mean of {', '.join(o['classes']) or 'no class'}")


def main(args) -> int:
    import json

    t_files = _label_files(args.truth, "truth")
    if not t_files:
        raise ValueError(f"truth folder {args.truth} has no .txt label files")
    ncol = _columns(next(iter(t_files.values())))
    payload: dict = {"truth": str(args.truth), "pred": str(args.pred)}
    if ncol in (15, 16):
        result = score_detection(args.truth, args.pred, args.iou == LOOSE, args.max_distance, args.sampling)
        _print_detection(result)
        payload |= {"kind": "detection", "detection": result.as_dict()}
    elif ncol in (17, 18):
        iou = args.track_iou if args.track_iou is not None else (0.5 if args.iou_mode == "2d" else 0.25)
        out = score_tracking(args.truth, args.pred, iou, args.seqmap, args.stable_means, args.iou_mode)
        _print_tracking(out, iou, args.iou_mode)
        payload |= {"kind": "tracking", "tracking": out}
    else:
        first = next(iter(t_files.values()))
        raise ValueError(f"{first}:1: {ncol} columns is neither a KITTI object (15) nor a tracking (17) label file")
    if args.trajectories is not None:
        payload["prediction"] = score_trajectories(args.trajectories)
        print(json.dumps(payload["prediction"].get("all", {}), indent=1))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(payload, indent=2, default=float) + "\n")
        print(f"wrote {args.json}")
    return 0
