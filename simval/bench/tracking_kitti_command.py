"""``simval bench tracking-kitti``: SimpleTrack on KITTI tracking with AB3DMOT's PointRCNN detections.

Runs the batched tracker over the KITTI sequences (``../shared/data/kitti_tracking``: PointRCNN detections, oxts
poses, calibration), one tracker per class as AB3DMOT does, in the world frame of the oxts poses, and scores the
tracks with the AB3DMOT-compatible evaluation of ``simval.metrics.kitti_eval`` (sAMOTA / AMOTA / MOTA at 3D IoU 0.25
by default, ``--iou``), under the reference's rule (per-track means re-averaged every pass, as AB3DMOT's published
figures) and with per-track means computed once, beside AB3DMOT's released output scored the same way (the
re-averaging can drop a whole track by a rounding step; docs/tracking.md) and AB3DMOT's published rows at the same
IoU (``AB3DMOT_PUBLISHED``: 0.25 and 0.5; none at other thresholds). Frames per second count only
``Tracker.update`` (AB3DMOT's figures also exclude loading), on one thread.

``--write DIR`` exports the tracks in KITTI format, one file per sequence with every class (track ids made unique
across the classes), floats written exactly (``simval.io.kitti_export.write_tracking_output``), and the sequence map
``DIR/evaluate_tracking.seqmap``: ``simval score --truth DATA/label_02 --pred DIR --seqmap DIR/evaluate_tracking.seqmap
--track-iou IOU`` (with ``--stable-means`` for the other rule) reproduces the printed figures exactly.

PointRCNN scores are logits; the tracker receives ``sigmoid(logit)`` (monotone, so the evaluation's score sweep is
unchanged) so that its score thresholds are probabilities; the written track scores go back to logits (``--scores``),
as AB3DMOT's output, because the evaluation averages the scores of each track. Output 2D boxes and observation
angles (the evaluation's small-object and DontCare rules use the boxes) are those of the detection that last updated
each track, as AB3DMOT writes them (``track_sequence(detection_2d=False)`` projects the tracked 3D box instead).

``--split train`` runs on the ten KITTI tracking training sequences outside the val split; ``--cv`` chooses the
per-class settings by cross-validation over val folds plus train (``simval.bench.tracking_kitti_cv``). The sequences,
the tracker runs and their evaluation are ``simval.bench.tracking_kitti``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from simval.bench.tracking_kitti import (
    AB3DMOT_FPS,
    AB3DMOT_PUBLISHED,
    AB3DMOT_PUBLISHED_OVERALL_SAMOTA,
    CLASS_KEYS,
    _class_of,
    ab3dmot_output_scores,
    ab3dmot_published,
    data_root,
    evaluate_class,
    load_sequence,
    published_iou,
    run_options,
    split_sequences,
    track_sequence,
    write_tracks,
)

NAME = "tracking-kitti"
HELP = "SimpleTrack on KITTI val (PointRCNN detections): sAMOTA/MOTA with AB3DMOT's evaluation, and FPS"
COLUMNS = (
    "class",
    "sAMOTA",
    "AB3DMOT",
    "sAMOTA (means once)",
    "AB3DMOT output (means once)",
    "MOTA",
    "AB3DMOT",
    "IDS",
    "FPS cpu",
    "FPS wall",
    "AB3DMOT FPS",
)


def add_arguments(parser) -> None:
    parser.add_argument("--split", choices=("val", "train"), default="val", help="sequences to run (default val)")
    parser.add_argument(
        "--config",
        choices=("kitti", "paper", "simpletrack", "ab3dmot"),
        default="kitti",
        help="tracker preset (default kitti; ab3dmot: AB3DMOT's own KITTI settings in this tracker)",
    )
    parser.add_argument("--iou", type=float, default=0.25, help="3D IoU threshold of the evaluation (default 0.25)")
    parser.add_argument(
        "--cv-leave-one-out", action="store_true", help="with --cv: one val sequence per fold (a check of the split)"
    )
    parser.add_argument("--cv-classes", nargs="+", choices=CLASS_KEYS, default=CLASS_KEYS, help="classes of --cv")
    parser.add_argument(
        "--cv-criterion",
        choices=("generalised", "single"),
        default="generalised",
        help="with --cv: choose by the mean sAMOTA over 3-D IoU 0.25 / 0.5 (and 0.7 for cars) under both scoring "
        "rules (default), or by sAMOTA at --iou with means computed once (the earlier rule)",
    )
    parser.add_argument(
        "--cv-bootstrap",
        type=int,
        default=200,
        metavar="N",
        help="with --cv: draws of the paired bootstrap over sequences against AB3DMOT's output (default 200; 0 none)",
    )
    parser.add_argument(
        "--scores",
        choices=("logit", "probability"),
        default="logit",
        help="scale of the written track scores (default logit: PointRCNN's raw scale, as AB3DMOT's output)",
    )
    parser.add_argument(
        "--cv",
        action="store_true",
        help="cross-validated choice of the per-class settings over val folds + train (simval.bench.tracking_kitti_cv)",
    )
    parser.add_argument(
        "--ab3dmot-ego",
        action="store_true",
        help="with --config ab3dmot: AB3DMOT's own ego-motion estimate (reproduces its output exactly)",
    )
    parser.add_argument("--data", type=Path, default=None, help="kitti_tracking folder (default ../shared/data/...)")
    parser.add_argument(
        "--write",
        type=Path,
        default=None,
        metavar="DIR",
        help="also export the tracks in KITTI format (DIR/SEQ.txt, exact floats, + DIR/evaluate_tracking.seqmap) "
        "for simval score or other KITTI tools",
    )


def _preset(name: str):
    from perception.tracking import ab3dmot_kitti_config, kitti_config, paper_diou_config, simpletrack_config

    presets = {
        "kitti": kitti_config,
        "paper": paper_diou_config,
        "simpletrack": simpletrack_config,
        "ab3dmot": ab3dmot_kitti_config,
    }
    return presets[name]()


def main(args) -> int:
    from simval.bench.common import machine_info, print_table, write_json

    root = data_root(args.data)
    if args.cv and args.write is not None:
        raise ValueError("--write exports the tracks of one run; it does not apply to --cv")
    if args.cv:
        return main_cv(args, root)
    split = args.split
    seqs = [load_sequence(root, n, nf) for n, nf in split_sequences(root, split)]
    config = _preset(args.config)
    options = run_options(args.config, args.ab3dmot_ego)
    ab3dmot_run = ab3dmot_output_scores(root, args.iou) if split == "val" else None
    published = ab3dmot_published(args.iou)  # AB3DMOT's rows at this IoU (None: it published none there)
    outputs: dict | None = {} if args.write is not None else None
    per_class, rows = score_classes(seqs, config, args, options, published, ab3dmot_run, outputs)
    means = mean_samotas(per_class, published, ab3dmot_run)
    # AB3DMOT's mean of its three class rows (89.95 at 0.25); its README's "overall" (89.62) is printed below the table
    rows.append(("mean", means["mean"], means["ab3dmot"], means["mean_stable"], means["ab3dmot_output"], *[""] * 6))
    joint_frames, joint_wall, joint_cpu = joint_tracking_time(seqs, config, options)
    rows.append(("all classes", "", "", "", "", "", "", "", joint_frames / joint_cpu, joint_frames / joint_wall, ""))
    title = f"SimpleTrack ({config.name}) on KITTI {split}, {len(seqs)} sequences, 3D IoU {args.iou}"
    print_table(title, COLUMNS, rows, width=160)
    print_notes(args.iou, published, ab3dmot_run)
    written = None
    if outputs is not None:
        paths = write_tracks(args.write, outputs, seqs)
        written = str(args.write)
        print(
            f"wrote {len(paths) - 1} sequences of tracks to {args.write}; re-score with: simval score --truth "
            f"{root / 'label_02'} --pred {args.write} --seqmap {paths[-1]} --track-iou {args.iou:g} [--stable-means]"
        )
    payload = {
        "split": split,
        "tracks_written": written,
        "ab3dmot_published_overall_samota": AB3DMOT_PUBLISHED_OVERALL_SAMOTA[published_iou(args.iou)]
        if published
        else None,
        "sequences": [s.name for s in seqs],
        "config": config.name,
        "iou": args.iou,
        "per_class": per_class,
        "mean_samota": means["mean"],
        "mean_samota_stable_means": means["mean_stable"],
        "all_classes_fps_cpu": joint_frames / joint_cpu,
        "all_classes_fps_wall": joint_frames / joint_wall,
        "machine": machine_info(),
    }
    write_json(args.json, payload)
    return 0


def main_cv(args, root: Path) -> int:
    """``--cv``: the cross-validated choice of the per-class settings (``simval.bench.tracking_kitti_cv``)."""
    from simval.bench import tracking_kitti_cv as cv
    from simval.bench.common import machine_info, write_json

    result = cv.run(
        root, args.iou, tuple(args.cv_classes), args.cv_leave_one_out, args.cv_bootstrap, criterion=args.cv_criterion
    )
    folds = [f["held_out"] for f in next(iter(result.values()))["folds"]]
    cv.print_report(result, len(folds))
    payload = {"iou": args.iou, "criterion": args.cv_criterion, "folds": folds, "classes": result}
    write_json(args.json, {**payload, "machine": machine_info()})
    return 0


def score_classes(seqs, config, args, options: dict, published, ab3dmot_run, outputs) -> tuple[dict, list]:
    """Each class tracked and scored over ``seqs``: ({class: figures for the JSON}, table rows)."""
    logit = args.scores == "logit"
    rows, per_class = [], {}
    for key in CLASS_KEYS:
        res, stable, (wall, cpu), frames = evaluate_class(seqs, config, key, args.iou, logit, outputs, **options)
        ref = published[key] if published else None
        per_class[key] = {
            **res.as_dict(),
            "samota_stable_means": stable.samota,
            "fps_wall": frames / wall,
            "fps_cpu": frames / cpu,
            "frames": frames,
            "ab3dmot_published": ref,
            "ab3dmot_fps": AB3DMOT_FPS[key],
            "ab3dmot_output_rescored": ab3dmot_run[key] if ab3dmot_run else None,
        }
        rows.append(
            (
                key,
                res.samota * 100,
                ref["samota"] if ref else "",
                stable.samota * 100,
                ab3dmot_run[key]["samota_stable"] * 100 if ab3dmot_run else "",
                res.best.mota * 100,
                ref["mota"] if ref else "",
                res.best.id_switches,
                frames / cpu,
                frames / wall,
                AB3DMOT_FPS[key],
            )
        )
    return per_class, rows


def mean_samotas(per_class: dict, published, ab3dmot_run) -> dict:
    """Class means (%) of sAMOTA under both rules, of AB3DMOT's published rows and of its rescored output ("" when
    there is none)."""
    from simval.metrics.kitti_eval import mean_of_defined

    ab3dmot_out_mean = ""
    if ab3dmot_run:
        ab3dmot_out_mean = mean_of_defined([ab3dmot_run[k]["samota_stable"] for k in CLASS_KEYS]) * 100
    return {
        "mean": mean_of_defined([per_class[k]["samota"] for k in CLASS_KEYS]) * 100,
        "mean_stable": mean_of_defined([per_class[k]["samota_stable_means"] for k in CLASS_KEYS]) * 100,
        "ab3dmot": float(np.mean([published[k]["samota"] for k in CLASS_KEYS])) if published else "",
        "ab3dmot_output": ab3dmot_out_mean,
    }


def joint_tracking_time(seqs, config, options: dict) -> tuple[int, float, float]:
    """All classes in one tracker, as the pipeline runs it: (frames, wall s, CPU s) of ``Tracker.update``."""
    joint_wall = joint_cpu = 0.0
    joint_frames = 0
    for seq in seqs:
        _, w, c = track_sequence(seq, config, tuple(_class_of(k) for k in CLASS_KEYS), **options)
        joint_wall, joint_cpu = joint_wall + w, joint_cpu + c
        joint_frames += min(seq.num_frames, len(seq.poses))
    return joint_frames, joint_wall, joint_cpu


def print_notes(iou: float, published, ab3dmot_run) -> None:
    """What the table's columns compare, and AB3DMOT's own output scored the same way."""
    if published:
        overall = AB3DMOT_PUBLISHED_OVERALL_SAMOTA[published_iou(iou)]
        where = f"its published rows at 3D IoU {iou:g} (overall {overall})"
    else:
        where = f"none: it published rows at 3D IoU {' and '.join(f'{t:g}' for t in AB3DMOT_PUBLISHED)} only"
    print(
        f"sAMOTA: AB3DMOT's evaluation as published (per-track means re-averaged every pass); AB3DMOT: {where}. "
        "'means once': the same evaluation with each track's mean computed once, beside AB3DMOT's released val "
        "output scored so (docs/tracking.md: the re-averaging moves KITTI cyclist sAMOTA by points)."
    )
    if ab3dmot_run:
        print(
            "AB3DMOT's own output, scored by the same evaluation (reference rule): "
            + ", ".join(f"{k} {v['samota'] * 100:.2f}" for k, v in ab3dmot_run.items())
        )
