from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from perception.core.classes import ObjectClass
from perception.tracking import paper_diou_config
from simval.bench import tracking_kitti as tk


@pytest.fixture(scope="module")
def kitti_root(shared_data):
    return tk.data_root(shared_data / "kitti_tracking")


def test_ground_truth_detections_are_tracked_almost_perfectly(kitti_root):
    """KITTI truth fed as detections through the world frame (oxts poses) and back into camera boxes must score
    nearly perfectly: the chain of frames, poses, box conversions and life cycle loses nothing."""
    from simval.metrics.kitti_eval import kitti_mot_sequence
    from simval.metrics.tracking import evaluate_amota

    seq = tk.load_sequence(kitti_root, "0003", 144)
    gt = seq.gt
    cars = gt.select((gt.type_name == "Car") & (gt.track_id >= 0))
    # varied confidences (logits): with one constant score the evaluation's per-track score means fall on either side
    # of its own thresholds by rounding
    logits = np.random.default_rng(0).uniform(0.0, 8.0, len(cars))
    seq.detections = replace(cars, score=logits)
    car_cfg = replace(paper_diou_config().for_class(ObjectClass.CAR), min_hits=1)
    cfg = paper_diou_config().with_class(ObjectClass.CAR, car_cfg)
    out, wall, cpu = tk.track_sequence(seq, cfg, (ObjectClass.CAR,))
    assert wall > 0 and cpu > 0
    assert len(out) >= 0.97 * len(cars)
    res = evaluate_amota([kitti_mot_sequence(gt, out, "car", seq.num_frames)], iou_threshold=0.5, mode="3d")
    # sAMOTA, not the best-MOTA pass: the written scores are the exact logits, and the best pass is taken at one of
    # the evaluation's own score thresholds, which here leaves out the tracks of lowest mean score
    assert res.samota > 0.98
    assert res.best.id_switches == 0 and res.best.fp == 0 and res.best.precision == 1.0


def test_projected_2d_boxes_cover_the_detectors_boxes(kitti_root):
    """The 2D boxes written for the evaluation (projection of the 3D box) agree with PointRCNN's own 2D boxes."""
    seq = tk.load_sequence(kitti_root, "0012", 78)
    det = seq.detections
    ours = tk.project_2d(det.boxes_cam, seq.calib.P2)
    theirs = det.bbox2d
    inter_w = np.clip(np.minimum(ours[:, 2], theirs[:, 2]) - np.maximum(ours[:, 0], theirs[:, 0]), 0, None)
    inter_h = np.clip(np.minimum(ours[:, 3], theirs[:, 3]) - np.maximum(ours[:, 1], theirs[:, 1]), 0, None)
    area = lambda b: (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])  # noqa: E731
    iou = inter_w * inter_h / (area(ours) + area(theirs) - inter_w * inter_h)
    assert np.median(iou) > 0.9


def test_written_scores_return_to_the_detector_logits():
    logits = np.array([-0.85, 0.0, 2.2, 6.1])
    np.testing.assert_allclose(tk._logit(1.0 / (1.0 + np.exp(-logits))), logits, atol=1e-9)
    decayed = tk._logit(np.array([0.0, 1e-20, 1.0]))  # a fully decayed score stays finite and ordered
    assert np.isfinite(decayed).all() and decayed[0] <= decayed[1] < decayed[2]


def test_track_scores_are_written_as_the_exact_detector_logits():
    """A track score that is a detection's probability goes back to that detection's logit bit for bit (the
    evaluation thresholds at the scores themselves); a decayed score goes through the logit function."""
    logits = np.array([-0.8512, 0.0, 2.2031, 6.1007, 9.2874])
    probs = 1.0 / (1.0 + np.exp(-logits))
    out = tk._to_logits(np.array([probs[3], probs[0], probs[4] * 0.5]), probs, logits)
    assert out[0] == logits[3] and out[1] == logits[0]
    assert out[2] == pytest.approx(tk._logit(np.array([probs[4] * 0.5]))[0])


@pytest.mark.parametrize("name, frames", [("0006", 270), ("0012", 78)])
def test_ab3dmot_preset_reproduces_ab3dmots_output_exactly(kitti_root, name, frames):
    """AB3DMOT's settings in this tracker, in the camera frame, with its ego-motion estimate and its output rule
    (last detection's 2D box and score): every box, 2D box and score of AB3DMOT's released val output, and the same
    track identities (a one-to-one map of ids)."""
    from perception.data.kitti_format import read_tracking_labels
    from perception.tracking import ab3dmot_kitti_config

    seq = tk.load_sequence(kitti_root, name, frames)
    ref_all = read_tracking_labels(kitti_root / "ab3dmot_reference_output" / "tracks_pointrcnn_val_H1" / f"{name}.txt")
    compared = 0
    for key in tk.CLASS_KEYS:
        out, _, _ = tk.track_sequence(
            seq, ab3dmot_kitti_config(), (tk._class_of(key),), camera_frame=True, detection_2d=True, ab3dmot_ego=True
        )
        ref = ref_all.select(np.array([t.lower() == key for t in ref_all.type_name]))
        assert len(out) == len(ref), key
        o = np.lexsort((out.boxes_cam[:, 0], out.frame))
        r = np.lexsort((ref.boxes_cam[:, 0], ref.frame))
        assert np.array_equal(out.frame[o], ref.frame[r])
        a, b = out.boxes_cam[o], ref.boxes_cam[r]
        np.testing.assert_allclose(a[:, :6], b[:, :6], atol=1e-5, err_msg=key)  # written with %f (6 decimals)
        turn = np.angle(np.exp(1j * (a[:, 6] - b[:, 6])))  # AB3DMOT writes some headings beyond pi
        np.testing.assert_allclose(turn, 0.0, atol=1e-5, err_msg=key)
        np.testing.assert_allclose(out.bbox2d[o], ref.bbox2d[r], atol=2e-6, err_msg=key)
        np.testing.assert_allclose(out.score[o], ref.score[r], atol=2e-6, err_msg=key)
        pairs = set(zip(out.track_id[o].tolist(), ref.track_id[r].tolist(), strict=True))
        assert len(pairs) == len({a for a, _ in pairs}) == len({b for _, b in pairs}), key
        compared += len(out)
    assert compared > 100


def test_cross_validation_folds_partition_the_val_sequences(kitti_root):
    from simval.bench import tracking_kitti_cv as cv

    val = sorted(n for n, _ in tk.split_sequences(kitti_root, "val"))
    folds = [n for fold in cv.VAL_FOLDS for n in fold]
    assert sorted(folds) == val and len(folds) == len(set(folds))
    train = {n for n, _ in tk.split_sequences(kitti_root, "train")}
    assert not train & set(val) and len(train) == 10


def test_cross_validation_candidates_are_distinct_and_start_from_ab3dmot():
    from perception.tracking import ab3dmot_kitti_config
    from simval.bench import tracking_kitti_cv as cv

    for key in tk.CLASS_KEYS:
        cands = cv.candidates(key)
        assert cands[0].name == "ab3dmot" and cands[0].config == ab3dmot_kitti_config().for_class(tk._class_of(key))
        assert len({repr(c.config) for c in cands}) == len(cands) > 10
        assert len({c.name for c in cands}) == len(cands)


def test_kitti_config_ships_the_cross_validation_choice():
    """The shipped preset is, per class, the candidate ``--cv`` chose on train + all of val (docs/tracking.md)."""
    from perception.tracking import kitti_config
    from simval.bench import tracking_kitti_cv as cv

    chosen = {
        "car": "two-stage, min_hits 1",
        "pedestrian": "max_age 4, coasted score x0.5",
        "cyclist": "coasted score x0.5",
    }
    for key, name in chosen.items():
        by_name = {c.name: c.config for c in cv.candidates(key)}
        assert kitti_config().for_class(tk._class_of(key)) == by_name[name]


def test_run_options_reject_ab3dmots_ego_estimate_outside_its_preset():
    assert tk.run_options("ab3dmot", ab3dmot_ego=True)["camera_frame"]
    assert not tk.run_options("kitti")["camera_frame"] and tk.run_options("kitti")["detection_2d"]
    with pytest.raises(ValueError, match="--ab3dmot-ego: only with --config ab3dmot"):
        tk.run_options("kitti", ab3dmot_ego=True)


def test_ab3dmot_ego_estimate_needs_the_camera_frame(kitti_root):
    from perception.tracking import ab3dmot_kitti_config

    seq = tk.load_sequence(kitti_root, "0012", 78)
    with pytest.raises(ValueError, match="ab3dmot_ego: .* camera frame"):
        tk.track_sequence(seq, ab3dmot_kitti_config(), (tk._class_of("car"),), ab3dmot_ego=True)


@pytest.mark.parametrize("criterion", ["generalised", "single"])
def test_cross_validation_scores_each_val_sequence_with_a_choice_made_without_it(kitti_root, tmp_path, criterion):
    """Two short val sequences as two folds, one train sequence, three candidates: each fold's choice is the best by
    the criterion on train + the other fold, the CV figure scores the held-out outputs together, and a second run
    reads the cache."""
    from simval.bench import tracking_kitti_cv as cv

    train = [tk.load_sequence(kitti_root, "0017", 145)]
    val = [tk.load_sequence(kitti_root, "0012", 78), tk.load_sequence(kitti_root, "0014", 106)]
    cands = cv.candidates("car")[:3]
    folds = (("0012",), ("0014",))
    r = cv.cross_validate(train, val, "car", 0.25, folds, cands, tmp_path, criterion=criterion)
    assert len(list(tmp_path.rglob("*.pkl"))) == len(cands) * 3
    mot = cv.tracked_outputs([*train, *val], "car", cands, tmp_path)
    for f, (held,) in zip(r["folds"], folds, strict=True):
        names = ["0017", *(n for (n,) in folds if n != held)]
        if criterion == "single":
            scores = {c.name: cv._samota(mot, dict.fromkeys(names, c.name), names, 0.25) for c in cands}
        else:  # the mean over 0.25 / 0.5 / 0.7 and both rules
            rules = [(t, st) for t in (0.25, 0.5, 0.7) for st in (True, False)]
            per = {
                c.name: [cv._samota(mot, dict.fromkeys(names, c.name), names, t, st) for t, st in rules] for c in cands
            }
            scores = {k: float(np.mean(v)) for k, v in per.items()}
        assert scores[f["choice"]] == pytest.approx(max(scores.values()))
        assert f["selection_score"] == pytest.approx(scores[f["choice"]])
    choice = {held: f["choice"] for f, (held,) in zip(r["folds"], folds, strict=True)}
    assert r["cv_val_samota"] == pytest.approx(cv._samota(mot, choice, ["0012", "0014"], 0.25))
    # the report holds every threshold of the class, the held-out outputs scored at each
    assert set(r["report"]["cv_val"]) == {"0.25", "0.5", "0.7", "idf1", "hota"}
    assert r["report"]["cv_val"]["0.25"]["samota"] == pytest.approx(r["cv_val_samota"])
    assert r["report"]["cv_val"]["0.7"]["samota"] <= r["report"]["cv_val"]["0.25"]["samota"] + 1e-9
    again = cv.cross_validate(train, val, "car", 0.25, folds, cands, tmp_path, criterion=criterion)
    assert again["cv_val_samota"] == r["cv_val_samota"]


def test_cross_validation_refuses_an_unknown_criterion(kitti_root, tmp_path):
    from simval.bench import tracking_kitti_cv as cv

    with pytest.raises(ValueError, match="criterion: 'best' is not one of generalised, single"):
        cv.cross_validate([], [], "car", 0.25, (), [], tmp_path, criterion="best")


def _one_track_sequence(n: int, offset: float = 0.0):
    from simval.metrics.tracking import MotSequence

    gt = np.repeat(np.array([[5.0, 0, 0, 4, 2, 1.5, 0]]), n, 0)
    trk = gt + [offset, 0, 0, 0, 0, 0, 0]
    frames = np.arange(n)
    return MotSequence(n, frames, np.zeros(n, int), gt, np.zeros(n, bool), frames, np.ones(n, int), trk,
                       np.full(n, 0.9), np.zeros(n, bool))  # fmt: skip


def test_paired_bootstrap_compares_the_same_draws():
    from simval.bench import tracking_kitti_cv as cv

    good = [_one_track_sequence(n) for n in (40, 60, 80)]
    missed = [_one_track_sequence(40, offset=10.0), *good[1:]]  # the first sequence never matched
    same = cv.paired_bootstrap(good, good, 0.25, resamples=20, seed=1)
    assert same["p05"] == same["median"] == same["p95"] == 0.0 and same["share_below_zero"] == 0.0
    better = cv.paired_bootstrap(good, missed, 0.25, resamples=50, seed=1)
    assert better["p95"] > better["p05"] >= 0.0 and better["median"] > 0.0 and better["share_below_zero"] == 0.0
    assert cv.paired_bootstrap(good, missed, 0.25, resamples=50, seed=1) == better  # seeded
    with pytest.raises(ValueError, match="paired_bootstrap: 3 and 2 sequences"):
        cv.paired_bootstrap(good, good[:2], 0.25, resamples=5)
    # a draw of sequences without truth of the class has no sAMOTA (n/a): left out and counted, not a NaN percentile
    from dataclasses import replace

    s = good[0]
    empty = {k: getattr(s, k)[:0] for k in ("gt_frame", "gt_id", "gt_boxes", "gt_ignored")}
    no_truth = replace(s, **empty, gt_num_trajectories=-1)
    mixed = cv.paired_bootstrap([no_truth, good[1]], [no_truth, missed[1]], 0.25, resamples=40, seed=3)
    assert 0 < mixed["draws_without_truth"] < 40 and np.isfinite(mixed["median"])
    with pytest.raises(ValueError, match="--cv-bootstrap: -1 draws"):
        cv.run(Path("nowhere"), 0.25, ("car",), resamples=-1)


def test_published_rows_follow_the_evaluation_iou():
    """AB3DMOT published its table at 3D IoU 0.25 and 0.5: each threshold gets its own rows, others none."""
    assert tk.ab3dmot_published(0.25)["cyclist"]["samota"] == 93.78
    assert tk.ab3dmot_published(0.5)["cyclist"]["samota"] == 92.05
    assert tk.ab3dmot_published(0.5)["car"]["mota"] == 84.81
    assert tk.ab3dmot_published(0.7) is None and tk.ab3dmot_published(0.3) is None


def _tiny_root(shared_data, tmp_path, name="0012"):
    """A kitti_tracking folder holding one val sequence (links to the shared files)."""
    src, root = shared_data / "kitti_tracking", tmp_path / "kitti_tracking"
    parts = ["label_02", "calib", "oxts"] + [
        f"pointrcnn_val/pointrcnn_{c}_val" for c in ("Car", "Pedestrian", "Cyclist")
    ]
    for part in parts:
        (root / part).mkdir(parents=True)
        (root / part / f"{name}.txt").symlink_to(src / part / f"{name}.txt")
    seqmap = (src / "evaluate_tracking.seqmap.val").read_text().splitlines()
    (root / "evaluate_tracking.seqmap.val").write_text(next(ln for ln in seqmap if ln.startswith(name)) + "\n")
    return root


def test_bench_at_iou_05_compares_with_the_05_rows_and_exports_tracks_that_rescore_exactly(
    shared_data, tmp_path, capsys
):
    """``--iou 0.5`` puts AB3DMOT's IoU-0.5 rows beside the run (not the 0.25 ones); ``--write DIR`` exports the
    tracks in KITTI format, and ``simval score`` of that folder gives the run's figures exactly, under both rules."""
    import json

    from simval.cli import main

    root, out, js = _tiny_root(shared_data, tmp_path), tmp_path / "tracks", tmp_path / "bench.json"
    args = ["bench", "tracking-kitti", "--data", str(root), "--iou", "0.5", "--json", str(js), "--write", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    bench = json.loads(js.read_text())
    for key in tk.CLASS_KEYS:
        assert bench["per_class"][key]["ab3dmot_published"] == tk.AB3DMOT_PUBLISHED[0.5][key]
    assert bench["ab3dmot_published_overall_samota"] == 87.43
    assert "92.570" in printed and "93.340" not in printed  # car sAMOTA at 0.5, not at 0.25
    assert sorted(p.name for p in out.iterdir()) == ["0012.txt", "evaluate_tracking.seqmap"]
    lines = (out / "0012.txt").read_text().splitlines()
    assert {ln.split()[2] for ln in lines} == {"Car", "Pedestrian", "Cyclist"} and all(
        len(ln.split()) == 18 for ln in lines
    )
    for stable, key in ((False, "samota"), (True, "samota_stable_means")):
        score = ["score", "--truth", str(root / "label_02"), "--pred", str(out), "--track-iou", "0.5"]
        score += ["--seqmap", str(out / "evaluate_tracking.seqmap"), "--json", str(tmp_path / "s.json")]
        assert main(score + (["--stable-means"] if stable else [])) == 0
        again = json.loads((tmp_path / "s.json").read_text())["tracking"]["per_class"]
        for cls in tk.CLASS_KEYS:
            assert again[cls]["samota"] == bench["per_class"][cls][key], (cls, key)  # exactly
            if not stable:
                assert again[cls]["mota"] == bench["per_class"][cls]["mota"]
    cv_and_write = ["bench", "tracking-kitti", "--data", str(root), "--iou", "0.5", "--cv", "--write", str(out)]
    assert main(cv_and_write) == 2 and "--write" in capsys.readouterr().err
