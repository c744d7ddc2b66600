import numpy as np
import pytest

from perception.core.boxes import wrap_angle
from perception.core.iou import reference_iou
from perception.data.kitti_format import (
    cam_to_lidar_boxes,
    cam_to_upright_boxes,
    lidar_poses,
    lidar_to_cam_boxes,
    read_calib,
    read_object_labels,
    read_oxts,
    read_pointrcnn_detections,
    read_seqmap,
    read_tracking_labels,
    write_tracking_labels,
)


def test_tracking_labels_and_round_trip_to_lidar(shared_data):
    kt = shared_data / "kitti_tracking"
    labels = read_tracking_labels(kt / "label_02" / "0001.txt")
    assert len(labels) == sum(1 for ln in (kt / "label_02" / "0001.txt").read_text().splitlines() if ln.strip())
    assert np.all(np.diff(labels.frame) >= 0)
    assert set(labels.type_name) >= {"Car", "DontCare"}
    calib = read_calib(kt / "calib" / "0001.txt")
    objs = labels.select(~labels.is_dontcare)
    lidar = cam_to_lidar_boxes(objs.boxes_cam, calib)
    back = lidar_to_cam_boxes(lidar, calib)
    np.testing.assert_allclose(back[:, :6], objs.boxes_cam[:, :6], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(back[:, 6] - objs.boxes_cam[:, 6]), 0.0, atol=1e-12)
    # LiDAR frame: cars ahead of the sensor (x forward), box centre about half a car height above the bottom
    assert np.median(lidar[:, 0]) > 0
    np.testing.assert_allclose(lidar[:, 5], objs.boxes_cam[:, 3])  # h
    np.testing.assert_allclose(lidar[:, 3], objs.boxes_cam[:, 5])  # l


def test_upright_boxes_preserve_camera_geometry(shared_data):
    """The calibration-free re-labelling of the camera axes keeps IoUs; the LiDAR boxes give almost the same."""
    kt = shared_data / "kitti_tracking"
    labels = read_tracking_labels(kt / "label_02" / "0001.txt")
    objs = labels.select(~labels.is_dontcare & (labels.frame == 10))
    up = cam_to_upright_boxes(objs.boxes_cam)
    # bottom of the box is the KITTI y (down) coordinate
    np.testing.assert_allclose(up[:, 2] - up[:, 5] / 2, -objs.boxes_cam[:, 1])
    lidar = cam_to_lidar_boxes(objs.boxes_cam, read_calib(kt / "calib" / "0001.txt"))
    shifted = objs.boxes_cam.copy()
    shifted[:, 0] += 0.3
    up2 = cam_to_upright_boxes(shifted)
    lidar2 = cam_to_lidar_boxes(shifted, read_calib(kt / "calib" / "0001.txt"))
    for i in range(len(objs)):
        a = reference_iou(up[i], up2[i], "3d")
        b = reference_iou(lidar[i], lidar2[i], "3d")
        assert 0 < a < 1
        assert abs(a - b) < 0.02  # the LiDAR frame is tilted by ~1 degree against the camera


def test_calib_formats_agree(shared_data):
    obj = read_calib(shared_data / "kitti_tracking" / "calib" / "0001.txt")
    bare = read_calib(shared_data / "lidar_samples_mmdet3d" / "kitti" / "000008.txt")
    np.testing.assert_allclose(obj.P2, bare.P2)
    vis = read_calib(shared_data / "kitti_object_samples" / "kitti_object_vis" / "calib" / "000000.txt")
    assert vis.P2.shape == (3, 4) and not np.allclose(vis.R0_rect, np.eye(3))


def test_raw_calib_keys(tmp_path, shared_data):
    text = (shared_data / "kitti_tracking" / "calib" / "0001.txt").read_text()
    raw = text.replace("R0_rect:", "R_rect").replace("Tr_velo_to_cam:", "Tr_velo_cam").replace("P2:", "P2:")
    (tmp_path / "raw.txt").write_text(raw)
    a, b = read_calib(shared_data / "kitti_tracking" / "calib" / "0001.txt"), read_calib(tmp_path / "raw.txt")
    np.testing.assert_array_equal(a.velo_to_rect, b.velo_to_rect)


def test_object_labels_pointrcnn_oxts(shared_data):
    gt = read_object_labels(shared_data / "kitti_object_samples" / "pointpillars_demo" / "val" / "000134_gt.txt")
    assert len(gt) == 17 and set(gt.type_name) <= {"Car", "Pedestrian", "Cyclist", "DontCare"}
    assert np.isnan(gt.score).all()
    det = read_pointrcnn_detections(shared_data / "kitti_tracking" / "pointrcnn_val" / "pointrcnn_Car_val" / "0001.txt")
    assert len(det) > 100 and set(det.type_name) == {"Car"} and np.isfinite(det.score).all()
    seqs = read_seqmap(shared_data / "kitti_tracking" / "evaluate_tracking.seqmap.val")
    assert [s for s, _ in seqs][:2] == ["0001", "0006"] and dict(seqs)["0001"] == 448
    oxts = read_oxts(shared_data / "kitti_tracking" / "oxts" / "0001.txt")
    poses = lidar_poses(oxts, read_calib(shared_data / "kitti_tracking" / "calib" / "0001.txt"))
    assert poses.shape == (len(oxts), 4, 4)
    rot = poses[:, :3, :3]
    eye = np.broadcast_to(np.eye(3), rot.shape)
    np.testing.assert_allclose(rot @ rot.transpose(0, 2, 1), eye, atol=1e-6)  # Tr_imu_to_velo has 7 digits
    travelled = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1).sum()
    # the distance integrated from the OXTS forward velocity (column 8, vf, at 10 Hz) agrees with the poses
    integrated = np.sum(np.abs(oxts[:-1, 8])) * 0.1
    assert travelled == pytest.approx(integrated, rel=0.05)  # packets are not exactly 0.1 s apart


def test_write_then_read_tracking(tmp_path, shared_data):
    labels = read_tracking_labels(
        shared_data / "kitti_tracking" / "ab3dmot_reference_output" / "tracks_pointrcnn_val_H1" / "0012.txt"
    )
    write_tracking_labels(tmp_path / "0012.txt", labels)
    again = read_tracking_labels(tmp_path / "0012.txt")
    np.testing.assert_allclose(again.boxes_cam, labels.boxes_cam, atol=1e-6)
    np.testing.assert_array_equal(again.track_id, labels.track_id)
    np.testing.assert_allclose(again.score, labels.score, atol=1e-6)


GOOD = "0 1 Car 0 0 -1.5 10 20 60 80 1.5 1.6 3.9 1.0 1.7 20.0 -1.57"


@pytest.mark.parametrize(
    "lines, match",
    [
        ([GOOD, "0 2 Car 0 0 -1.5 10 20 60 80 1.5 1.6 3.9 1.0 1.7 20.0"], r"bad\.txt:2: expected 17 or 18 columns"),
        ([GOOD, GOOD.replace("20.0", "nan", 1)], r"bad\.txt:2: column 'z' is not finite"),
        ([GOOD.replace("Car", "Spaceship")], r"bad\.txt:1: unknown object type 'Spaceship'"),
        ([GOOD.replace("0 1 Car", "5 1 Car"), GOOD], r"bad\.txt:2: frame id 0 after frame 5"),
        ([GOOD, GOOD], r"bad\.txt:2: track id 1 appears twice in frame 0"),
        ([GOOD.replace("1.5 1.6 3.9", "1.5 0 3.9")], r"bad\.txt:1: non-positive box size"),
        ([GOOD.replace("-1.57", "abc")], r"bad\.txt:1: column 'ry' is not a number"),
        ([GOOD.replace("Car 0 0", "Car 0 1.5")], r"bad\.txt:1: column 'occluded' is not an integer: '1\.5'"),
        ([GOOD.replace("Car 0 0", "Car 0 4")], r"bad\.txt:1: column 'occluded' must be one of -1, 0, 1, 2, 3, got '4'"),
        ([GOOD.replace("Car 0 0", "Car 2.5 0")], r"bad\.txt:1: column 'truncated' must be -1 or in \[0, 2\], got '2"),
        ([GOOD.replace("Car 0 0", "Car -0.5 0")], r"bad\.txt:1: column 'truncated' must be -1 or in \[0, 2\]"),
        ([GOOD.replace("0 1 Car", "0.5 1 Car")], r"bad\.txt:1: column 'frame' is not an integer: '0\.5'"),
        ([GOOD.replace("0 1 Car", "0 1.5 Car")], r"bad\.txt:1: column 'track_id' is not an integer: '1\.5'"),
    ],
)
def test_bad_tracking_files(tmp_path, lines, match):
    path = tmp_path / "bad.txt"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=match):
        read_tracking_labels(path)


def test_bad_other_files(tmp_path):
    p = tmp_path / "det.txt"
    p.write_text("0,7,1,2,3,4,0.9,1.5,1.6,3.9,1,1.7,20,-1.5,0.1\n")
    with pytest.raises(ValueError, match=r"det\.txt:1: unknown type code 7"):
        read_pointrcnn_detections(p)
    p.write_text("0,2,1,2,3,4,0.9,1.5,1.6,3.9,1,1.7,20,-1.5\n")
    with pytest.raises(ValueError, match=r"det\.txt:1: expected 15 comma-separated columns, got 14"):
        read_pointrcnn_detections(p)
    p.write_text("0,2.5,1,2,3,4,0.9,1.5,1.6,3.9,1,1.7,20,-1.5,0.1\n")
    with pytest.raises(ValueError, match=r"det\.txt:1: column 'type' is not an integer: '2\.5'"):
        read_pointrcnn_detections(p)
    p.write_text("Car 0 0 -1.5 10 20 60 80 1.5 1.6 3.9 1.0 1.7 20.0\n")
    with pytest.raises(ValueError, match=r"det\.txt:1: expected 15 or 16 columns"):
        read_object_labels(p)
    p.write_text("Car 0 1.5 -1.5 10 20 60 80 1.5 1.6 3.9 1.0 1.7 20.0 -1.57\n")
    with pytest.raises(ValueError, match=r"det\.txt:1: column 'occluded' is not an integer: '1\.5'"):
        read_object_labels(p)
    p.write_text("Car 2.5 0 -1.5 10 20 60 80 1.5 1.6 3.9 1.0 1.7 20.0 -1.57\n")
    with pytest.raises(ValueError, match=r"det\.txt:1: column 'truncated' must be -1 or in \[0, 2\], got '2\.5'"):
        read_object_labels(p)
    p.write_text("Car 2 0 -1.5 10 20 60 80 1.5 1.6 3.9 1.0 1.7 20.0 -1.57\n")  # a level, as the devkit sample has
    assert read_object_labels(p).truncation.tolist() == [2.0]
    p.write_text("Car 0.25 1.0 -1.5 10 20 60 80 1.5 1.6 3.9 1.0 1.7 20.0 -1.57\n")  # integral floats are integers
    assert read_object_labels(p).occlusion.tolist() == [1]
    p.write_text("P2: 1 2 3\n")
    with pytest.raises(ValueError, match=r"det\.txt:1: P2 needs 12 numbers, got 3"):
        read_calib(p)
    p.write_text("1 2 3\n")
    with pytest.raises(ValueError, match=r"det\.txt:1: expected 30 OXTS values, got 3"):
        read_oxts(p)
    with pytest.raises(ValueError, match=r"boxes_cam: expected shape \(N, 7\)"):
        cam_to_upright_boxes(np.zeros((2, 6)))


def _six_decimals(labels) -> str:
    """Tracking lines with floats at six decimals (what ``write_tracking_labels`` once wrote)."""
    lines = []
    for i in range(len(labels)):
        x, y, z, h, w, length, ry = labels.boxes_cam[i]
        cols = [str(labels.frame[i]), str(labels.track_id[i]), labels.type_name[i], f"{labels.truncation[i]:g}"]
        cols += [str(labels.occlusion[i]), f"{labels.alpha[i]:.6f}", *(f"{v:.4f}" for v in labels.bbox2d[i])]
        cols += [f"{v:.6f}" for v in (h, w, length, x, y, z, ry, labels.score[i])]
        lines.append(" ".join(cols))
    return "\n".join(lines) + "\n"


def test_written_scores_keep_their_order_beyond_six_decimals(tmp_path):
    """Scores that differ only beyond the sixth decimal read back unequal and in the same order, and every float of
    the file reads back to the same double (six decimals made them ties, and the ties moved the sAMOTA thresholds)."""
    from dataclasses import replace

    base = read_tracking_labels_text(tmp_path, "\n".join([GOOD, GOOD.replace("0 1 Car", "0 2 Car")]))
    scores = np.array([0.7000001, 0.70000004])  # equal at six decimals
    labels = replace(base, score=scores, truncation=np.array([0.123456789, 0.0]), alpha=np.array([-1.2345678901, 0.5]))
    write_tracking_labels(tmp_path / "out.txt", labels)
    again = read_tracking_labels(tmp_path / "out.txt")
    np.testing.assert_array_equal(again.score, scores)
    assert again.score[0] > again.score[1]
    for field in ("truncation", "occlusion", "alpha", "bbox2d", "boxes_cam", "frame", "track_id"):
        np.testing.assert_array_equal(getattr(again, field), getattr(labels, field))
    cols = (tmp_path / "out.txt").read_text().splitlines()[1].split()
    assert cols[3] == "0" and cols[4] == "0"  # integral truncation and occlusion stay integers (devkit int columns)


def read_tracking_labels_text(tmp_path, text: str):
    path = tmp_path / "in.txt"
    path.write_text(text + "\n")
    return read_tracking_labels(path)


def _figures(gt, trk, num_frames, cls):
    """(sAMOTA under the reference's re-averaging, sAMOTA with means computed once, best MOTA) of one class."""
    from simval.metrics.kitti_eval import kitti_mot_sequence
    from simval.metrics.tracking import evaluate_amota

    seq = kitti_mot_sequence(gt, trk, cls, num_frames)
    ref, once = evaluate_amota([seq]), evaluate_amota([seq], stable_means=True)
    return ref.samota, once.samota, ref.best.mota


def _in_frame_order(a, b):
    """Two KittiLabels of one sequence as one, in frame order."""
    from dataclasses import fields, replace

    cat = {f.name: np.concatenate([getattr(a, f.name), getattr(b, f.name)]) for f in fields(a) if f.name != "source"}
    both = replace(a, **cat)
    return both.select(np.argsort(both.frame, kind="stable"))


def test_tracker_output_written_exactly_rescores_to_the_in_memory_figures(tmp_path, shared_data):
    """``write_tracking_output`` and ``write_tracking_labels`` write every float exactly: the written tracks re-score
    to the in-memory figures bit for bit under both rules (per-pass re-averaging and means computed once). Six
    decimals move them: the evaluation thresholds at the per-track mean scores themselves."""
    from dataclasses import replace

    from simval.io.kitti_export import tracking_output_text, write_tracking_output

    kt = shared_data / "kitti_tracking"
    gt = read_tracking_labels(kt / "label_02" / "0012.txt")
    released = read_tracking_labels(kt / "ab3dmot_reference_output" / "tracks_pointrcnn_val_H1" / "0012.txt")
    # 1. AB3DMOT's tracks with probability scores (full double precision): the reference rule's figure moves
    probs = replace(released, score=1.0 / (1.0 + np.exp(-released.score)))
    # 2. the truth cars as perfect tracks, each with a false-positive twin 50 m aside scored 3e-7 below it: the twin
    #    is left out at its car's threshold unless six decimals round both to one score (the means-once figure moves)
    cars = gt.select((gt.type_name == "Car") & (gt.track_id >= 0))
    score = 0.4 + 0.01 * cars.track_id + 4e-7
    twins = replace(
        cars, track_id=cars.track_id + 1000, boxes_cam=cars.boxes_cam + [50.0, 0, 0, 0, 0, 0, 0], score=score - 3e-7
    )
    near_ties = _in_frame_order(replace(cars, score=score), twins)
    moved = []
    for name, trk, cls in (("probabilities", probs, "pedestrian"), ("near_ties", near_ties, "car")):
        in_memory = _figures(gt, trk, 78, cls)
        again = read_tracking_labels(write_tracking_output(tmp_path / f"{name}.txt", trk))
        assert _figures(gt, again, 78, cls) == in_memory, name  # exactly, under both rules
        for field in ("score", "boxes_cam", "bbox2d", "alpha", "frame", "track_id"):
            np.testing.assert_array_equal(getattr(again, field), getattr(trk, field))
        write_tracking_labels(tmp_path / f"{name}_labels.txt", trk)  # the label writer is exact too
        assert _figures(gt, read_tracking_labels(tmp_path / f"{name}_labels.txt"), 78, cls) == in_memory, name
        (tmp_path / "six.txt").write_text(_six_decimals(trk))
        rounded = _figures(gt, read_tracking_labels(tmp_path / "six.txt"), 78, cls)
        moved.append([a != b for a, b in zip(rounded, in_memory, strict=True)])
    assert moved[0][0] and moved[1][1]  # six decimals move the reference rule's figure, then the means-once one
    # 17 columns where there is no score; numbers any KITTI reader parses
    line = tracking_output_text(replace(cars.select(slice(0, 1)), score=np.array([np.nan]))).split()
    assert len(line) == 17 and float(line[13]) == cars.boxes_cam[0, 0]
    with pytest.raises(ValueError, match="frame order"):
        write_tracking_output(tmp_path / "bad.txt", cars.select(np.argsort(-cars.frame, kind="stable")))
