"""Cross-validated choice of the per-class KITTI tracker settings (``simval bench tracking-kitti --cv``).

The KITTI tracking training sequences outside the val split are too few and too unlike val for pedestrians and
cyclists (``docs/tracking.md``) to choose settings on alone, and choosing on val while reporting val is not a test.
So the 11 val sequences are split into ``VAL_FOLDS`` (fixed by sequence id); for each fold the setting of each class
is chosen, among a small list of candidates, by sAMOTA on the train sequences plus the other folds, and run on the
held-out fold. The val figure reported is the evaluation of the held-out outputs of all folds together: no sequence
is scored with a setting that saw it. Beside it: the choice on train alone (scored on val), and the choice on train +
all of val, which is what ``kitti_config`` ships (a user running on other data would run that one); its val figure
is in-sample and printed as such.

Tracker outputs are cached per (class, setting, sequence) under ``runs/cache/tracking_kitti_cv`` (pickles named by a
hash of the setting), so an interrupted search resumes and a second run only re-evaluates.
"""

from __future__ import annotations

import hashlib
import pickle
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

# val sequences split round-robin by id (sorted): fold k holds every fourth sequence from the k-th
VAL_FOLDS = (("0001", "0012", "0016"), ("0006", "0013", "0018"), ("0008", "0014", "0019"), ("0010", "0015"))
CACHE_DIR = Path("runs/cache/tracking_kitti_cv")
RUN_OPTIONS = "lidar frame, world ego motion, detection 2D boxes, exact logits"  # as ``tracked_outputs`` runs


@dataclass(frozen=True)
class Candidate:
    name: str  # what changes against AB3DMOT's setting of the class
    config: object  # ClassConfig


def candidates(key: str) -> list[Candidate]:
    """Settings tried for one class: AB3DMOT's own (with its matching rule and filter), one change at a time from it
    (association threshold and affinity, matcher and matching rule, min_hits, max_age, how long and with what score
    coasted tracks are reported, SimpleTrack's two-stage association and births from score >= 0.5, our Kalman
    noise), and a few pairs of those changes."""
    from perception.tracking import Affinity, KalmanConfig, Matching, ab3dmot_kitti_config
    from simval.bench.tracking_kitti import _class_of

    base = ab3dmot_kitti_config().for_class(_class_of(key))
    thr = {"car": (-0.1, -0.4), "pedestrian": (-0.2, -0.6), "cyclist": (-1.5, -3.0)}[key]
    other_affinity = {
        "car": ((Affinity.DIOU_3D, -0.2), (Affinity.CENTRE_DISTANCE, -2.0)),
        "pedestrian": ((Affinity.DIOU_3D, -0.4), (Affinity.CENTRE_DISTANCE, -1.0)),
        "cyclist": ((Affinity.GIOU_3D, -0.4), (Affinity.DIOU_3D, -0.4)),
    }[key]
    other_matching = Matching.GREEDY if base.matching is Matching.HUNGARIAN else Matching.HUNGARIAN

    def ages(n: int) -> dict:
        return {"max_age": n, "output_coasted": n}

    two_stage = {"score_threshold": 0.5, "second_stage_score": 0.0, "second_stage_threshold": base.match_threshold}
    changes: list[tuple[str, dict]] = [
        ("ab3dmot", {}),
        ("thresholded matching", {"threshold_after_matching": False}),
        (f"threshold {thr[0]}", {"match_threshold": thr[0]}),
        (f"threshold {thr[1]}", {"match_threshold": thr[1]}),
        *[
            (f"{a.name} > {t}", {"affinity": a, "match_threshold": t, "second_stage_threshold": t})
            for a, t in other_affinity
        ],
        (other_matching.name.lower(), {"matching": other_matching}),
        *[(f"min_hits {m}", {"min_hits": m}) for m in (1, 2, 3) if m != base.min_hits],
        *[(f"max_age {n}", ages(n)) for n in (base.max_age - 1, base.max_age + 1, base.max_age + 3) if n >= 0],
        ("coasted 1 frame", {"output_coasted": min(1, base.max_age)}),
        ("coasted score x0.5", {"score_decay": 0.5}),
        ("two-stage 0.5 / 0.0", two_stage),
        ("births >= 0.5", {"score_threshold": 0.5}),
        ("our kalman", {"kalman": KalmanConfig()}),
        ("two-stage, min_hits 1", {**two_stage, "min_hits": 1}),
        (f"max_age {base.max_age + 1}, coasted score x0.5", {**ages(base.max_age + 1), "score_decay": 0.5}),
    ]
    out, seen = [], set()
    for name, kw in changes:
        cfg = replace(base, **kw)
        if repr(cfg) not in seen:  # a change that is no change for this class (e.g. coasting already 1 frame)
            seen.add(repr(cfg))
            out.append(Candidate(name, cfg))
    return out


def _cache_path(cache_dir: Path, key: str, cand: Candidate, seq_name: str) -> Path:
    # the run options of ``tracked_outputs`` are part of the key
    digest = hashlib.sha1((repr(cand.config) + RUN_OPTIONS).encode()).hexdigest()[:16]
    return cache_dir / key / digest / f"{seq_name}.pkl"


def tracked_outputs(seqs, key: str, cands: list[Candidate], cache_dir: Path = CACHE_DIR) -> dict:
    """{(candidate name, sequence name): MotSequence} for every pair, tracking where the cache has no output."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from perception.tracking import TrackerConfig
    from simval.bench.tracking_kitti import _class_of, track_sequence
    from simval.metrics.kitti_eval import kitti_mot_sequence

    out = {}
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns) as progress:
        task = progress.add_task(f"{key}: tracking", total=len(cands) * len(seqs))
        for cand in cands:
            config = TrackerConfig().with_class(_class_of(key), cand.config)
            for seq in seqs:
                path = _cache_path(cache_dir, key, cand, seq.name)
                if path.is_file():
                    labels = pickle.loads(path.read_bytes())
                else:
                    labels, _, _ = track_sequence(seq, config, (_class_of(key),), detection_2d=True)
                    path.parent.mkdir(parents=True, exist_ok=True)
                    tmp = path.with_suffix(".tmp")
                    tmp.write_bytes(pickle.dumps(labels))
                    tmp.replace(path)  # a whole file or none: an interrupted run resumes cleanly
                out[cand.name, seq.name] = kitti_mot_sequence(seq.gt, labels, key, seq.num_frames)
                progress.advance(task)
    return out


def _samota(mot: dict, choice: dict[str, str], names: list[str], iou: float) -> float:
    """sAMOTA (%) of the sequences ``names``, each tracked with the candidate ``choice[name]``."""
    from simval.metrics.tracking import evaluate_amota

    return evaluate_amota([mot[choice[n], n] for n in names], iou_threshold=iou, mode="3d").samota * 100


def _best(mot: dict, cands: list[Candidate], names: list[str], iou: float) -> tuple[str, float, dict[str, float]]:
    """The candidate of best sAMOTA over ``names`` (ties: the earlier in the list, AB3DMOT's own first)."""
    scores = {c.name: _samota(mot, dict.fromkeys(names, c.name), names, iou) for c in cands}
    name = max(scores, key=lambda k: (scores[k], -[c.name for c in cands].index(k)))
    return name, scores[name], scores


def cross_validate(
    train,
    val,
    key: str,
    iou: float,
    folds: tuple[tuple[str, ...], ...] = VAL_FOLDS,
    cands: list[Candidate] | None = None,
    cache_dir: Path = CACHE_DIR,
) -> dict:
    """The cross-validated val figure of one class, the per-fold choices, and the train-only and all-data choices.
    ``folds``: the partition of the val sequences (``VAL_FOLDS``, or one sequence per fold); ``cands`` default
    ``candidates(key)``."""
    cands = candidates(key) if cands is None else cands
    mot = tracked_outputs([*train, *val], key, cands, cache_dir)
    train_names, val_names = [s.name for s in train], [s.name for s in val]
    if sorted(n for fold in folds for n in fold) != sorted(val_names):
        raise ValueError(f"folds {folds} do not partition the val sequences {val_names}")
    held_out, per_fold = {}, []
    for k, fold in enumerate(folds):
        selection = train_names + [n for n in val_names if n not in fold]
        name, score, _ = _best(mot, cands, selection, iou)
        held_out.update(dict.fromkeys(fold, name))
        fold_score = _samota(mot, dict.fromkeys(fold, name), list(fold), iou)
        per_fold.append(
            {
                "fold": k,
                "held_out": list(fold),
                "choice": name,
                "selection_samota": score,
                "held_out_samota": fold_score,
            }
        )
        print(f"{key} fold {k} {'/'.join(fold)}: {name!r} (train + other folds {score:.2f}, held out {fold_score:.2f})")
    cv = _samota(mot, held_out, val_names, iou)
    train_choice, train_score, _ = _best(mot, cands, train_names, iou)
    all_choice, all_score, all_scores = _best(mot, cands, train_names + val_names, iou)
    val_of = {c.name: _samota(mot, dict.fromkeys(val_names, c.name), val_names, iou) for c in cands}
    return {
        "candidates": [c.name for c in cands],
        "folds": per_fold,
        "cv_val_samota": cv,
        "train_only": {"choice": train_choice, "train_samota": train_score, "val_samota": val_of[train_choice]},
        "all_data": {"choice": all_choice, "train_val_samota": all_score, "val_samota_in_sample": val_of[all_choice]},
        "ab3dmot_setting_val_samota": val_of.get("ab3dmot"),
        "val_samota_per_candidate_diagnostic": val_of,
        "train_val_samota_per_candidate": all_scores,
    }


def run(root: Path, iou: float, classes, leave_one_out: bool = False) -> dict:
    """``leave_one_out``: one val sequence per fold instead of ``VAL_FOLDS`` (a check of the fold split)."""
    from simval.bench.tracking_kitti import AB3DMOT, load_sequence, split_sequences

    train = [load_sequence(root, n, nf) for n, nf in split_sequences(root, "train")]
    val = [load_sequence(root, n, nf) for n, nf in split_sequences(root, "val")]
    folds = tuple((s.name,) for s in val) if leave_one_out else VAL_FOLDS
    out = {}
    for key in classes:
        out[key] = cross_validate(train, val, key, iou, folds)
        out[key]["ab3dmot_published"] = AB3DMOT[key]["samota"]
    return out


def print_report(result: dict, num_folds: int = len(VAL_FOLDS)) -> None:
    """The cross-validated val figures beside AB3DMOT's, the other choices' val figures, and what each fold chose."""
    from simval.bench.common import print_table

    columns = (
        ("CV val", lambda r: r["cv_val_samota"]),
        ("AB3DMOT", lambda r: r["ab3dmot_published"]),
        ("train-only choice", lambda r: r["train_only"]["val_samota"]),
        ("AB3DMOT's setting here", lambda r: r["ab3dmot_setting_val_samota"]),
        ("shipped (in-sample)", lambda r: r["all_data"]["val_samota_in_sample"]),
    )
    rows = [(key, *(f(r) for _, f in columns)) for key, r in result.items()]
    if len(result) == 3:
        rows.append(("mean", *(float(np.mean([f(r) for r in result.values()])) for _, f in columns)))
    print_table(
        f"KITTI val sAMOTA (%), {num_folds}-fold cross-validation over sequences (train + other folds choose)",
        ["class", *(name for name, _ in columns)],
        rows,
        width=140,
    )
    for key, r in result.items():
        print(f"{key}: " + "; ".join(f"fold {f['fold']} {f['choice']!r}" for f in r["folds"]))
        print(f"{key}: train-only {r['train_only']['choice']!r}; shipped (train + val) {r['all_data']['choice']!r}")
