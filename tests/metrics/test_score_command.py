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
    assert car["ap40"] == pytest.approx(20 / 40)  # precision 1 up to recall 1/2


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
