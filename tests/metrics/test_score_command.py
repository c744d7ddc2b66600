import json

import numpy as np
import pytest

from simval.cli import main


def _with_scores(src, dst, scores_from=0.9):
    lines = [ln for ln in src.read_text().splitlines() if ln.strip() and "DontCare" not in ln]
    dst.write_text("".join(f"{ln} {scores_from - 0.01 * i:.3f}\n" for i, ln in enumerate(lines)))


def test_score_detection_folders(tmp_path, shared_data, capsys):
    truth, pred = tmp_path / "truth", tmp_path / "pred"
    truth.mkdir()
    pred.mkdir()
    src = shared_data / "kitti_object_samples" / "pointpillars_demo" / "val" / "000134_gt.txt"
    (truth / "000134.txt").write_text(src.read_text())
    _with_scores(src, pred / "000134.txt")
    (truth / "000135.txt").write_text(src.read_text())  # no prediction file: nothing detected in that frame
    out = tmp_path / "scores.json"
    assert main(["score", "--truth", str(truth), "--pred", str(pred), "--json", str(out)]) == 0
    assert "Detection AP" in capsys.readouterr().out
    d = json.loads(out.read_text())
    assert d["kind"] == "detection"
    car = d["detection"]["iou"]["Car"]["3d"]["hard"]
    assert car["num_gt"] == 6 and car["num_det"] == 3  # 3 cars in each of the two frames, found in the first
    # default: the KITTI devkit's rules; its thresholds are the 3 TP scores (one sample point each, few objects)
    assert d["detection"]["rules"].startswith("KITTI devkit") and d["detection"]["levels"][2].startswith("hard: 2-D")
    assert car["ap40"] == pytest.approx(2 / 40) and car["ap11"] == pytest.approx(1 / 11)
    exact = tmp_path / "exact.json"
    assert main(["score", "--truth", str(truth), "--pred", str(pred), "--sampling", "exact", "--json", str(exact)]) == 0
    car = json.loads(exact.read_text())["detection"]["iou"]["Car"]["3d"]["hard"]
    assert car["ap40"] == pytest.approx(20 / 40)  # exact sampling: precision 1 up to recall 1/2


def test_score_tracking_perfect_tracker(tmp_path, shared_data):
    truth, pred = tmp_path / "truth", tmp_path / "pred"
    truth.mkdir()
    pred.mkdir()
    src = shared_data / "kitti_tracking" / "label_02" / "0012.txt"
    (truth / "0012.txt").write_text(src.read_text())
    _with_scores(src, pred / "0012.txt", scores_from=5.0)
    out = tmp_path / "t.json"
    assert main(["score", "--truth", str(truth), "--pred", str(pred), "--json", str(out)]) == 0
    t = json.loads(out.read_text())["tracking"]
    car = t["per_class"]["car"]
    assert car["mota"] == pytest.approx(1.0) and car["fp"] == 0 and car["fn"] == 0
    assert car["clear_mot"]["idf1"] == pytest.approx(1.0) and car["hota"]["hota"] == pytest.approx(1.0)


def test_score_trajectories(tmp_path, shared_data):
    truth, pred = tmp_path / "truth", tmp_path / "pred"
    truth.mkdir()
    pred.mkdir()
    src = shared_data / "kitti_object_samples" / "pointpillars_demo" / "val" / "000134_gt.txt"
    (truth / "000134.txt").write_text(src.read_text())
    _with_scores(src, pred / "000134.txt")
    gt = np.cumsum(np.ones((4, 12, 2)) * 0.1, axis=1)
    trajs = np.stack([gt, gt + 1.0], axis=1)  # mode 0 exact, mode 1 off by sqrt(2) m
    np.savez(tmp_path / "traj.npz", trajs=trajs, scores=np.tile([0.4, 0.6], (4, 1)), gt=gt, labels=np.zeros(4, int))
    out = tmp_path / "s.json"
    args = ["score", "--truth", str(truth), "--pred", str(pred), "--trajectories", str(tmp_path / "traj.npz")]
    assert main(args + ["--json", str(out)]) == 0
    p = json.loads(out.read_text())["prediction"]["all"]["12"]
    assert p["1"]["min_ade"] == pytest.approx(np.sqrt(2)) and p["3"]["min_ade"] == pytest.approx(0.0)


def test_score_bad_input(tmp_path, capsys):
    truth, pred = tmp_path / "truth", tmp_path / "pred"
    truth.mkdir()
    pred.mkdir()
    (truth / "000001.txt").write_text("Car 0 0 -1.5 10 20 60 80 1.5 1.6 3.9 1.0 1.7 20.0 -1.57\n")
    (pred / "000002.txt").write_text("Car 0 0 -1.5 10 20 60 80 1.5 1.6 3.9 1.0 1.7 20.0 -1.57 0.9\n")
    assert main(["score", "--truth", str(truth), "--pred", str(pred)]) == 2
    assert "000002.txt: no truth file 000002.txt" in capsys.readouterr().err
    (pred / "000002.txt").unlink()
    (pred / "000001.txt").write_text("Car 0 0 -1.5 10 20 60 80 1.5 1.6 3.9 1.0 nan 20.0 -1.57 0.9\n")
    assert main(["score", "--truth", str(truth), "--pred", str(pred)]) == 2
    assert "000001.txt:1: column 'y' is not finite" in capsys.readouterr().err
    (truth / "000001.txt").write_text("1 2 3\n")
    assert main(["score", "--truth", str(truth), "--pred", str(pred)]) == 2
    assert "3 columns is neither" in capsys.readouterr().err
    assert main(["score", "--truth", str(tmp_path / "nope"), "--pred", str(pred)]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_score_tracking_frames_beyond_the_sequence(tmp_path, shared_data, capsys):
    truth, pred = tmp_path / "truth", tmp_path / "pred"
    truth.mkdir()
    pred.mkdir()
    src = shared_data / "kitti_tracking" / "label_02" / "0012.txt"
    (truth / "0012.txt").write_text(src.read_text())
    (pred / "0012.txt").write_text("500 1 Car 0 0 -1.5 10 20 60 80 1.5 1.6 3.9 1.0 1.7 20.0 -1.57 0.9\n")
    seqmap = tmp_path / "seqmap.txt"
    seqmap.write_text("0012 empty 000000 000077\n")
    assert main(["score", "--truth", str(truth), "--pred", str(pred), "--seqmap", str(seqmap)]) == 2
    assert (
        "0012.txt: tracker output frame 500 (object 1 of the class) is beyond the 78 frames" in capsys.readouterr().err
    )


def test_score_tracking_stable_means_flag(tmp_path, shared_data):
    """``--stable-means``: per-track means computed once, as ``evaluate_kitti_tracking(stable_means=True)``."""
    from simval.metrics.kitti_eval import evaluate_kitti_tracking

    kt = shared_data / "kitti_tracking"
    released = kt / "ab3dmot_reference_output" / "tracks_pointrcnn_val_H1"
    seqmap = tmp_path / "seqmap"
    seqmap.write_text(next(x for x in (kt / "evaluate_tracking.seqmap.val").read_text().splitlines() if "0015" in x))
    out = tmp_path / "t.json"
    args = ["score", "--truth", str(kt / "label_02"), "--pred", str(released), "--seqmap", str(seqmap)]
    assert main(args + ["--stable-means", "--json", str(out)]) == 0
    got = json.loads(out.read_text())["tracking"]["per_class"]
    expected = evaluate_kitti_tracking(kt / "label_02", released, seqmap, stable_means=True).per_class
    reference = evaluate_kitti_tracking(kt / "label_02", released, seqmap).per_class
    for cls in ("car", "pedestrian", "cyclist"):
        assert got[cls]["samota"] == pytest.approx(expected[cls].samota, abs=1e-12)
    assert any(expected[c].samota != reference[c].samota for c in ("car", "pedestrian", "cyclist"))


def _tracking_folder(path, shared_data, names, source=None):
    path.mkdir()
    src = source or shared_data / "kitti_tracking" / "label_02"
    for n in names:
        (path / f"{n}.txt").write_text((src / f"{n}.txt").read_text())
    return path


def _perfect(value: float) -> bool:
    """1 up to rounding, and never above it (IoU of identical boxes is clipped at 1: no 100.00000000000002 %)."""
    return value == pytest.approx(1.0, abs=1e-12) and value <= 1.0


@pytest.mark.parametrize("scores", ["none", "ones"])
def test_score_tracking_truth_against_itself_is_100_everywhere(tmp_path, shared_data, capsys, scores):
    """The truth scored against itself: 100 for every figure of every class (sequence 0000 has 22 pedestrian boxes,
    fewer than the 40 recall points). As the truth file itself (17 columns: no scores, every box scored alike, as the
    KITTI devkit) and with every score written as 1.0; both are one operating point (sAMOTA = MOTA at full recall)."""
    truth = _tracking_folder(tmp_path / "truth", shared_data, ["0000"])
    pred = _tracking_folder(tmp_path / "pred", shared_data, ["0000"])
    if scores == "ones":
        lines = (pred / "0000.txt").read_text().splitlines()
        (pred / "0000.txt").write_text("".join(f"{ln} 1.0\n" for ln in lines if ln.strip()))
    out = tmp_path / "t.json"
    assert main(["score", "--truth", str(truth), "--pred", str(pred), "--json", str(out)]) == 0
    captured = capsys.readouterr()
    assert ("no score column" in captured.err) == (scores == "none")
    t = json.loads(out.read_text())["tracking"]
    for cls, r in list(t["per_class"].items()) + [("overall", t["overall"])]:
        for k in ("samota", "amota", "amotp", "mota", "motp"):
            assert _perfect(r[k]), (cls, k, r[k])
        assert (r["id_switches"], r["fragmentations"], r["fp"], r["fn"]) == (0, 0, 0, 0), cls
        if cls == "overall":
            assert _perfect(r["idf1"]) and _perfect(r["hota"]) and r["classes"] == ["car", "pedestrian", "cyclist"]
            continue
        assert _perfect(r["mt"]) and r["ml"] == 0.0 and _perfect(r["recall"]) and _perfect(r["precision"]), cls
        for k in ("mota", "recall", "precision", "idf1", "idp", "idr"):
            assert _perfect(r["clear_mot"][k]), (cls, k)
        assert r["clear_mot"]["motp"] == pytest.approx(0.0, abs=1e-12)  # py-motmetrics' MOTP: mean 1 - IoU
        for k in ("hota", "deta", "assa", "loca"):
            assert _perfect(r["hota"][k]), (cls, k)
    assert "100.000" in captured.out and "n/a" not in captured.out


def test_score_tracking_class_without_truth_is_na_and_left_out_of_the_means(tmp_path, shared_data, capsys):
    """Sequence 0001 has no cyclist; AB3DMOT's output has 75 cyclist boxes there. The cyclist row is n/a (NaN in the
    JSON, 'n/a' in the table) and the overall means are those of car and pedestrian (not 0 / -inf entering them)."""
    kt = shared_data / "kitti_tracking"
    truth = _tracking_folder(tmp_path / "truth", shared_data, ["0001"])
    pred = _tracking_folder(
        tmp_path / "pred", shared_data, ["0001"], kt / "ab3dmot_reference_output" / "tracks_pointrcnn_val_H1"
    )
    out = tmp_path / "t.json"
    assert main(["score", "--truth", str(truth), "--pred", str(pred), "--json", str(out)]) == 0
    table = capsys.readouterr().out
    t = json.loads(out.read_text())["tracking"]
    cyc, o = t["per_class"]["cyclist"], t["overall"]
    for k in ("samota", "amota", "amotp", "mota", "motp", "recall", "mt", "ml"):
        assert np.isnan(cyc[k]), k
    assert np.isnan(cyc["clear_mot"]["mota"]) and np.isnan(cyc["clear_mot"]["idf1"]) and np.isnan(cyc["hota"]["hota"])
    assert 0 < cyc["fp"] <= 75  # its false positives (less the ignored) still count, and add to the overall counts
    assert o["classes"] == ["car", "pedestrian"]
    for k in ("samota", "amota", "amotp", "mota", "motp"):
        parts = [t["per_class"][c][k] for c in ("car", "pedestrian")]
        assert np.isfinite(o[k]) and o[k] == pytest.approx(np.mean(parts)), k
    assert o["idf1"] == pytest.approx(np.mean([t["per_class"][c]["clear_mot"]["idf1"] for c in ("car", "pedestrian")]))
    assert o["fp"] == sum(t["per_class"][c]["fp"] for c in ("car", "pedestrian", "cyclist"))
    cyclist_row = next(line for line in table.splitlines() if "cyclist" in line)
    assert cyclist_row.count("n/a") >= 5 and "inf" not in table and "nan" not in table


def test_score_missing_prediction_files_warn_with_the_count(tmp_path, shared_data, capsys):
    """Sequences / frames without a prediction file are scored as empty with one warning line giving the count; a
    prediction folder without any file is an error naming the folder (exit 2)."""
    truth = _tracking_folder(tmp_path / "truth", shared_data, ["0000", "0012", "0013"])
    pred = _tracking_folder(tmp_path / "pred", shared_data, ["0012"])
    out = tmp_path / "t.json"
    assert main(["score", "--truth", str(truth), "--pred", str(pred), "--json", str(out)]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if "have no prediction file" in ln]
    assert len(err) == 1 and "2 of 3 sequences have no prediction file" in err[0] and "0000, 0013" in err[0]
    car = json.loads(out.read_text())["tracking"]["per_class"]["car"]
    n_car = sum(
        1 for n in ("0000", "0012", "0013") for ln in (truth / f"{n}.txt").read_text().splitlines() if " Car " in ln
    )
    assert 0 < car["fn"] < n_car  # the two missing sequences count as misses
    # detection: one of two frames without a prediction file
    dtruth, dpred = tmp_path / "dtruth", tmp_path / "dpred"
    dtruth.mkdir()
    dpred.mkdir()
    src = shared_data / "kitti_object_samples" / "pointpillars_demo" / "val" / "000134_gt.txt"
    for name in ("000134", "000135"):
        (dtruth / f"{name}.txt").write_text(src.read_text())
    _with_scores(src, dpred / "000134.txt")
    assert main(["score", "--truth", str(dtruth), "--pred", str(dpred)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "1 of 2 frames have no prediction file" in err[0] and "000135" in err[0]
    # prediction files without a single object: scored, with a warning
    (pred / "0012.txt").write_text("")
    assert main(["score", "--truth", str(truth), "--pred", str(pred)]) == 0
    assert f"the prediction files in {pred} hold no tracks at all" in capsys.readouterr().err
    # an empty prediction folder: an error naming it, for both kinds
    empty = tmp_path / "empty"
    empty.mkdir()
    for t in (truth, dtruth):
        assert main(["score", "--truth", str(t), "--pred", str(empty)]) == 2
        err = capsys.readouterr().err
        assert f"prediction folder {empty} has no .txt files" in err and len(err.strip().splitlines()) == 1


def _tracking_lines(shift_px=0.0, shift_m=0.0, score=True):
    """Two cars over 4 frames (17 columns, plus one score 0.9 when ``score``: one operating point, sAMOTA = MOTA);
    2-D boxes shifted right by ``shift_px``, 3-D boxes moved along x by ``shift_m``."""
    lines = []
    for f in range(4):
        for tid, (x1, x) in enumerate(((100.0, -4.0), (600.0, 4.0))):
            x1 += 10 * f + shift_px
            box = f"{x1:.2f} 150.00 {x1 + 80:.2f} 210.00 1.50 1.60 3.90 {x + shift_m:.2f} 1.70 {20.0 + f:.2f} 0.00"
            lines.append(f"{f} {tid} Car 0 0 0.00 {box}" + (" 0.90" if score else ""))
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(
    "shift_px, shift_m, mota_2d, mota_3d",
    [(0.0, 0.0, 1.0, 1.0), (40.0, 0.0, -1.0, 1.0), (0.0, 30.0, 1.0, -1.0), (20.0, 0.0, 1.0, 1.0)],
)
def test_score_tracking_2d_iou_mode(tmp_path, shift_px, shift_m, mota_2d, mota_3d):
    """--iou-mode 2d scores image boxes at IoU 0.5: a 40 px shift of an 80 px box (2-D IoU 1/3) misses every box
    there and nothing in 3D; a 3-D shift the reverse; a 20 px shift (IoU 0.6) is still a match."""
    truth, pred = tmp_path / "truth", tmp_path / "pred"
    truth.mkdir()
    pred.mkdir()
    (truth / "0000.txt").write_text(_tracking_lines(score=False))
    (pred / "0000.txt").write_text(_tracking_lines(shift_px, shift_m))
    got = {}
    for mode in ("2d", "3d"):
        out = tmp_path / f"{mode}.json"
        assert main(["score", "--truth", str(truth), "--pred", str(pred), "--iou-mode", mode, "--json", str(out)]) == 0
        t = json.loads(out.read_text())["tracking"]
        assert t["iou_mode"] == mode and t["iou_threshold"] == (0.5 if mode == "2d" else 0.25)
        got[mode] = t["per_class"]["car"]
    for mode, want in (("2d", mota_2d), ("3d", mota_3d)):
        car = got[mode]
        if want == 1.0:
            assert car["mota"] == pytest.approx(1.0) and car["samota"] == pytest.approx(1.0) and car["fn"] == 0
        else:  # nothing matched: 8 misses and 8 false positives
            assert car["fn"] == 8 and car["fp"] == 8 and car["mota"] == pytest.approx(-1.0)


def test_image_boxes_as_bev_iou_is_the_2d_iou():
    from simval.metrics.kitti_eval import image_boxes_as_bev
    from simval.metrics.overlap import box_iou_2d, pair_iou

    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 300, (200, 2))
    a = np.concatenate([xy, xy + rng.uniform(5, 100, (200, 2))], axis=1)
    b = a + rng.uniform(-40, 40, (200, 4))
    b[:, 2:] = np.maximum(b[:, 2:], b[:, :2] + 1)
    want = np.diag(box_iou_2d(a, b))
    got = pair_iou(image_boxes_as_bev(a), image_boxes_as_bev(b), mode="bev")
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert (want > 0).sum() > 50
