"""Cross-validated choice of the per-class KITTI tracker settings (``simval bench tracking-kitti --cv``).

The KITTI tracking training sequences outside the val split are too few and too unlike val for pedestrians and
cyclists (``docs/tracking.md``) to choose settings on alone, and choosing on val while reporting val is not a test.
So the 11 val sequences are split into ``VAL_FOLDS`` (fixed by sequence id); for each fold the setting of each class
is chosen, among a small list of candidates, by sAMOTA on the train sequences plus the other folds, and run on the
held-out fold. The val figure reported is the evaluation of the held-out outputs of all folds together: no sequence
is scored with a setting that saw it. Beside it: the choice on train alone (scored on val), and the choice on train +
all of val, which is what ``kitti_config`` ships (a user running on other data would run that one); its val figure
is in-sample and printed as such.

Choices are made by a criterion that generalises over localisation thresholds and scoring rules: the mean sAMOTA
over the 3-D IoU thresholds of ``SELECTION_IOUS`` (0.25, 0.5, and 0.7 for cars, as KITTI's own benchmark) under both
rules, per-track means computed once (``evaluate_amota(stable_means=True)``) and the reference's re-averaged means.
A setting chosen at one threshold can lose at a stricter one (the earlier choice at 0.25 fell behind AB3DMOT's
output at 0.5 and at Car 0.7). The reference's rule alone is not used: a rounding step decides there whether a long
track survives the thresholds taken from its own mean (on KITTI val cyclists that moves a setting's sAMOTA by up to
24 points, docs/tracking.md), and averaging it with the stable rule halves that noise. ``criterion="single"`` keeps
the earlier rule (sAMOTA at the evaluation's IoU, means once) for comparison. Every figure is reported under both
rules at every threshold, with MOTA, IDF1 and HOTA.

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
# 3-D IoU thresholds of the selection criterion and of the report, per class (cars also at KITTI's 0.7)
SELECTION_IOUS = {"car": (0.25, 0.5, 0.7), "pedestrian": (0.25, 0.5), "cyclist": (0.25, 0.5)}
CRITERIA = ("generalised", "single")  # the mean over SELECTION_IOUS x both rules; or sAMOTA at one IoU, means once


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


def _samota(mot: dict, choice: dict[str, str], names: list[str], iou: float, stable_means: bool = True) -> float:
    """sAMOTA (%) of the sequences ``names``, each tracked with the candidate ``choice[name]``; ``stable_means``:
    per-track means computed once (the selection rule) or re-averaged every pass (the reference's)."""
    from simval.metrics.tracking import evaluate_amota

    seqs = [mot[choice[n], n] for n in names]
    return evaluate_amota(seqs, iou_threshold=iou, mode="3d", stable_means=stable_means).samota * 100


def selection_score(mot: dict, choice: dict[str, str], names: list[str], ious: tuple[float, ...]) -> float:
    """The selection criterion: mean sAMOTA (%) over the thresholds ``ious`` and both scoring rules (NaN where the
    class has no truth in ``names``)."""
    values = [_samota(mot, choice, names, iou, stable) for iou in ious for stable in (True, False)]
    return float("nan") if any(np.isnan(values)) else float(np.mean(values))


def _best(mot: dict, cands: list[Candidate], names: list[str], ious: tuple[float, ...], single: bool = False):
    """The candidate of best criterion over ``names`` (ties: the earlier in the list, AB3DMOT's own first) ->
    (name, its score, {candidate: score}). ``single``: sAMOTA at ``ious[0]`` with means computed once."""

    def score(c: Candidate) -> float:
        choice = dict.fromkeys(names, c.name)
        return _samota(mot, choice, names, ious[0]) if single else selection_score(mot, choice, names, ious)

    scores = {c.name: score(c) for c in cands}
    order = [c.name for c in cands]
    name = max(scores, key=lambda k: (np.nan_to_num(scores[k], nan=-np.inf), -order.index(k)))
    return name, scores[name], scores


def figures(mot_seqs: list, ious: tuple[float, ...]) -> dict:
    """sAMOTA under both rules and the best-MOTA pass's MOTA at each IoU of ``ious``, plus IDF1 and HOTA (the tracks
    of that pass at the first IoU) of one set of MotSequences: the report's row for one tracker."""
    from simval.metrics.kitti_eval import identity_metrics
    from simval.metrics.tracking import evaluate_amota

    out: dict = {}
    for iou in ious:
        once = evaluate_amota(mot_seqs, iou_threshold=iou, mode="3d", stable_means=True)
        ref = evaluate_amota(mot_seqs, iou_threshold=iou, mode="3d", stable_means=False)
        out[f"{iou:g}"] = {
            "samota": once.samota * 100,
            "samota_reference": ref.samota * 100,
            "mota": ref.best.mota * 100,
        }
        if iou == ious[0]:
            counts, h = identity_metrics(mot_seqs, iou, min_track_score=ref.best.threshold)
            out["idf1"], out["hota"] = counts.idf1 * 100, h.hota * 100
    return out


def cross_validate(
    train,
    val,
    key: str,
    iou: float,
    folds: tuple[tuple[str, ...], ...] = VAL_FOLDS,
    cands: list[Candidate] | None = None,
    cache_dir: Path = CACHE_DIR,
    baseline: dict | None = None,
    resamples: int = 0,
    seed: int = 0,
    criterion: str = "generalised",
) -> dict:
    """The cross-validated val figure of one class, the per-fold choices, and the train-only and all-data choices.
    ``folds``: the partition of the val sequences (``VAL_FOLDS``, or one sequence per fold); ``cands`` default
    ``candidates(key)``; ``criterion``: ``generalised`` (mean sAMOTA over ``SELECTION_IOUS[key]`` and both rules) or
    ``single`` (sAMOTA at ``iou``, means once). Figures named ``*_samota`` are at ``iou`` with per-track means
    computed once, ``*_samota_reference`` the same outputs under the reference's re-averaging; ``report`` holds
    every threshold (``figures``). ``baseline``: {val sequence name: MotSequence} of another tracker (AB3DMOT's
    released output), scored the same way and compared with the held-out outputs by ``paired_bootstrap`` with
    ``resamples`` draws."""
    if criterion not in CRITERIA:
        raise ValueError(f"criterion: {criterion!r} is not one of {', '.join(CRITERIA)}")
    single = criterion == "single"
    ious = (iou,) if single else SELECTION_IOUS[key]
    report_ious = tuple(dict.fromkeys((iou, *SELECTION_IOUS[key])))
    cands = candidates(key) if cands is None else cands
    mot = tracked_outputs([*train, *val], key, cands, cache_dir)
    train_names, val_names = [s.name for s in train], [s.name for s in val]
    if sorted(n for fold in folds for n in fold) != sorted(val_names):
        raise ValueError(f"folds {folds} do not partition the val sequences {val_names}")
    held_out, per_fold = {}, []
    for k, fold in enumerate(folds):
        selection = train_names + [n for n in val_names if n not in fold]
        name, score, _ = _best(mot, cands, selection, ious, single)
        held_out.update(dict.fromkeys(fold, name))
        fold_score = _samota(mot, dict.fromkeys(fold, name), list(fold), iou)
        per_fold.append(
            {"fold": k, "held_out": list(fold), "choice": name, "selection_score": score, "held_out_samota": fold_score}
        )
        print(f"{key} fold {k} {'/'.join(fold)}: {name!r} (train + other folds {score:.2f}, held out {fold_score:.2f})")
    train_choice, train_score, _ = _best(mot, cands, train_names, ious, single)
    all_choice, all_score, all_scores = _best(mot, cands, train_names + val_names, ious, single)
    val_of = {c.name: _samota(mot, dict.fromkeys(val_names, c.name), val_names, iou) for c in cands}
    val_ref = {c.name: _samota(mot, dict.fromkeys(val_names, c.name), val_names, iou, False) for c in cands}
    ours = [mot[held_out[n], n] for n in val_names]
    bootstrap = None
    if baseline is not None and resamples > 0:
        bootstrap = paired_bootstrap(ours, [baseline[n] for n in val_names], iou, resamples, seed)
    report = {
        "cv_val": figures(ours, report_ious),
        "train_only": figures([mot[train_choice, n] for n in val_names], report_ious),
        "ab3dmot_setting": figures([mot["ab3dmot", n] for n in val_names], report_ious)
        if "ab3dmot" in val_of
        else None,
        "shipped_in_sample": figures([mot[all_choice, n] for n in val_names], report_ious),
        "ab3dmot_output": None if baseline is None else figures([baseline[n] for n in val_names], report_ious),
    }
    return {
        "criterion": criterion,
        "selection_ious": list(ious),
        "candidates": [c.name for c in cands],
        "folds": per_fold,
        "held_out_choice": held_out,
        "bootstrap_vs_baseline": bootstrap,
        "report": report,
        "cv_val_samota": _samota(mot, held_out, val_names, iou),
        "cv_val_samota_reference": _samota(mot, held_out, val_names, iou, False),
        "train_only": {
            "choice": train_choice,
            "train_score": train_score,
            "val_samota": val_of[train_choice],
            "val_samota_reference": val_ref[train_choice],
        },
        "all_data": {
            "choice": all_choice,
            "train_val_score": all_score,
            "val_samota_in_sample": val_of[all_choice],
            "val_samota_in_sample_reference": val_ref[all_choice],
        },
        "ab3dmot_setting_val_samota": val_of.get("ab3dmot"),
        "ab3dmot_setting_val_samota_reference": val_ref.get("ab3dmot"),
        "val_samota_per_candidate_diagnostic": val_of,
        "val_samota_reference_per_candidate_diagnostic": val_ref,
        "train_val_score_per_candidate": all_scores,
    }


def paired_bootstrap(ours: list, theirs: list, iou: float, resamples: int, seed: int = 0) -> dict:
    """sAMOTA difference (%, means computed once), ``ours`` minus ``theirs`` (MotSequences of the same sequences),
    over ``resamples`` draws of the sequences with replacement, the same draw for both: how much the comparison
    depends on which sequences happen to be in the split. -> percentiles 5 / 50 / 95 and the share of draws below 0.
    A draw of sequences without truth of the class (sAMOTA n/a) is left out and counted."""
    from simval.metrics.tracking import evaluate_amota

    if len(ours) != len(theirs) or not ours:
        raise ValueError(f"paired_bootstrap: {len(ours)} and {len(theirs)} sequences (need the same, at least one)")
    rng = np.random.default_rng(seed)
    diffs = []
    for _ in range(resamples):
        idx = rng.integers(0, len(ours), len(ours))
        a = evaluate_amota([ours[i] for i in idx], iou_threshold=iou, mode="3d", stable_means=True).samota
        b = evaluate_amota([theirs[i] for i in idx], iou_threshold=iou, mode="3d", stable_means=True).samota
        diffs.append(100.0 * (a - b))
    d = np.asarray(diffs)
    undefined = int(np.isnan(d).sum())
    d = d[~np.isnan(d)]
    p05, p50, p95 = np.percentile(d, [5, 50, 95]) if len(d) else (float("nan"),) * 3
    return {
        "resamples": resamples,
        "draws_without_truth": undefined,
        "seed": seed,
        "p05": float(p05),
        "median": float(p50),
        "p95": float(p95),
        "share_below_zero": float(np.mean(d < 0)) if len(d) else float("nan"),
    }


def run(
    root: Path,
    iou: float,
    classes,
    leave_one_out: bool = False,
    resamples: int = 200,
    seed: int = 0,
    criterion: str = "generalised",
) -> dict:
    """``leave_one_out``: one val sequence per fold instead of ``VAL_FOLDS`` (a check of the fold split);
    ``resamples``: draws of the paired bootstrap against AB3DMOT's released output (0: none); ``criterion``: as
    ``cross_validate``."""
    if resamples < 0:
        raise ValueError(f"--cv-bootstrap: {resamples} draws (need 0 for none, or more)")
    from perception.data.kitti_format import read_tracking_labels
    from simval.bench.tracking_kitti import ab3dmot_output_scores, ab3dmot_published, load_sequence, split_sequences
    from simval.metrics.kitti_eval import kitti_mot_sequence

    train = [load_sequence(root, n, nf) for n, nf in split_sequences(root, "train")]
    val = [load_sequence(root, n, nf) for n, nf in split_sequences(root, "val")]
    folds = tuple((s.name,) for s in val) if leave_one_out else VAL_FOLDS
    released = ab3dmot_output_scores(root, iou)
    released_dir = root / "ab3dmot_reference_output" / "tracks_pointrcnn_val_H1"
    files = {} if released is None else {s.name: read_tracking_labels(released_dir / f"{s.name}.txt") for s in val}
    out = {}
    for key in classes:
        baseline = None
        if released is not None:
            baseline = {s.name: kitti_mot_sequence(s.gt, files[s.name], key, s.num_frames) for s in val}
        out[key] = cross_validate(
            train, val, key, iou, folds, baseline=baseline, resamples=resamples, seed=seed, criterion=criterion
        )
        published = ab3dmot_published(iou)
        out[key]["ab3dmot_published"] = None if published is None else published[key]["samota"]
        out[key]["ab3dmot_output_samota"] = None if released is None else released[key]["samota_stable"] * 100
    return out


def print_report(result: dict, num_folds: int = len(VAL_FOLDS)) -> None:
    """The cross-validated val figures beside AB3DMOT's under both averaging rules, the other choices' val figures,
    and what each fold chose."""
    from simval.bench.common import print_table

    def ab3dmot_once(r):
        return float("nan") if r["ab3dmot_output_samota"] is None else r["ab3dmot_output_samota"]

    def nan_if_none(v):
        return float("nan") if v is None else v

    rules = (
        ("per-track means computed once", "", "AB3DMOT's output", ab3dmot_once),
        ("the reference's re-averaged means", "_reference", "AB3DMOT", lambda r: nan_if_none(r["ab3dmot_published"])),
    )
    for title, sfx, ab3dmot_name, ab3dmot in rules:
        columns = (
            ("CV val", lambda r, s=sfx: r["cv_val_samota" + s]),
            (ab3dmot_name, ab3dmot),
            ("train-only choice", lambda r, s=sfx: r["train_only"]["val_samota" + s]),
            ("AB3DMOT's setting here", lambda r, s=sfx: r["ab3dmot_setting_val_samota" + s]),
            ("shipped (in-sample)", lambda r, s=sfx: r["all_data"]["val_samota_in_sample" + s]),
        )
        rows = [(key, *(f(r) for _, f in columns)) for key, r in result.items()]
        if len(result) == 3:
            rows.append(("mean", *(float(np.mean([f(r) for r in result.values()])) for _, f in columns)))
        print_table(
            f"KITTI val sAMOTA (%), {title} ({num_folds}-fold cross-validation over sequences: train + the other "
            f"folds choose, criterion {next(iter(result.values()))['criterion']})",
            ["class", *(name for name, _ in columns)],
            rows,
            width=140,
        )
    print(
        "AB3DMOT's output: its released val tracks scored with means computed once; AB3DMOT: its published figures, "
        "which its released tracks reproduce under the reference's rule"
    )
    boot = {k: r["bootstrap_vs_baseline"] for k, r in result.items() if r.get("bootstrap_vs_baseline")}
    if boot:
        n = next(iter(boot.values()))["resamples"]
        print_table(
            f"CV val minus AB3DMOT's output, sAMOTA (means once), {n} draws of the val sequences with replacement",
            ["class", "5 %", "median", "95 %", "draws below 0"],
            [(k, b["p05"], b["median"], b["p95"], f"{100 * b['share_below_zero']:.0f} %") for k, b in boot.items()],
        )
    print_thresholds(result)
    for key, r in result.items():
        print(f"{key}: " + "; ".join(f"fold {f['fold']} {f['choice']!r}" for f in r["folds"]))
        print(f"{key}: train-only {r['train_only']['choice']!r}; shipped (train + val) {r['all_data']['choice']!r}")


THRESHOLD_ROWS = (
    ("CV val", "cv_val"),
    ("AB3DMOT's output", "ab3dmot_output"),
    ("train-only choice", "train_only"),
    ("shipped (in-sample)", "shipped_in_sample"),
)


def print_thresholds(result: dict) -> None:
    """One table: every class at every threshold of ``SELECTION_IOUS``, sAMOTA under both rules and MOTA, IDF1 and
    HOTA, for the cross-validated outputs beside AB3DMOT's released output scored identically; and the means over
    classes at the thresholds all classes share."""
    from simval.bench.common import print_table

    rows = []
    for key, r in result.items():
        for label, name in THRESHOLD_ROWS:
            f = r["report"].get(name)
            if f is None:
                continue
            for thr, v in f.items():
                if isinstance(v, dict):
                    rows.append((key, label, thr, v["samota"], v["samota_reference"], v["mota"], f["idf1"], f["hota"]))
    shared = [t for t in ("0.25", "0.5") if all(t in r["report"]["cv_val"] for r in result.values())]
    for label, name in THRESHOLD_ROWS[:2]:
        if len(result) > 1 and all(r["report"].get(name) for r in result.values()):
            for thr in shared:
                vals = [r["report"][name][thr] for r in result.values()]
                rows.append(
                    (
                        "mean",
                        label,
                        thr,
                        *(float(np.mean([v[k] for v in vals])) for k in ("samota", "samota_reference", "mota")),
                        "",
                        "",
                    )
                )
    print_table(
        "KITTI val at every 3-D IoU threshold: sAMOTA (means once / reference rule), MOTA (best pass, reference "
        "rule), IDF1 and HOTA (that pass's tracks, no ignore rules, first threshold) (%)",
        ["class", "tracker", "IoU", "sAMOTA once", "sAMOTA ref.", "MOTA", "IDF1", "HOTA"],
        rows,
        width=140,
    )
