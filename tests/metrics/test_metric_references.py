"""Our metrics against the references in ../shared/data: AB3DMOT's logs and table, py-motmetrics' expected values."""

import json
import re

import numpy as np
import pytest

from simval.bench.tracking_kitti import AB3DMOT_PUBLISHED, AB3DMOT_PUBLISHED_OVERALL_SAMOTA
from simval.io.motchallenge import read_motchallenge
from simval.metrics.kitti_eval import evaluate_kitti_tracking
from simval.metrics.overlap import box_iou_2d
from simval.metrics.tracking import FrameMatchInput, clear_mot

# AB3DMOT docs/KITTI.md, PointRCNN + AB3DMOT on KITTI val: sAMOTA, MOTA, MOTP, IDS, FRAG, FP, FN (percent / counts).
# The one copy of the table is the benchmark's (simval bench tracking-kitti compares with it): checked here.
PUBLISHED = {
    thr: {c: tuple(r[k] for k in ("samota", "mota", "motp", "ids", "frag", "fp", "fn")) for c, r in rows.items()}
    for thr, rows in AB3DMOT_PUBLISHED.items()
}
# The table's "Overall" row: mean of the classes for sAMOTA / MOTA / MOTP, sums for the counts. At 0.25 it prints
# sAMOTA 89.62, which is not the mean of its own rows (89.95); every other overall entry is.
PUBLISHED_OVERALL = {0.25: (89.95, 81.71, 74.74, 5, 80, 1071, 2821), 0.5: (87.43, 78.79, 75.30, 3, 186, 1468, 3139)}


def test_published_table_values():
    """The benchmark's copy of AB3DMOT's table, entry by entry as docs/KITTI.md prints it (a few spot values)."""
    assert PUBLISHED[0.25]["car"] == (93.34, 86.47, 79.40, 0, 15, 368, 766)
    assert PUBLISHED[0.5]["pedestrian"] == (77.68, 68.19, 68.55, 2, 132, 888, 2223)
    assert PUBLISHED[0.5]["cyclist"] == (92.05, 83.38, 77.52, 1, 5, 124, 99)
    assert AB3DMOT_PUBLISHED_OVERALL_SAMOTA == {0.25: 89.62, 0.5: PUBLISHED_OVERALL[0.5][0]}


@pytest.fixture(scope="module", params=[0.25, 0.5])
def ab3dmot(request, shared_data):
    kt = shared_data / "kitti_tracking"
    out = kt / "ab3dmot_reference_output"
    report = evaluate_kitti_tracking(
        kt / "label_02", out / "tracks_pointrcnn_val_H1", kt / "evaluate_tracking.seqmap.val", request.param
    )
    return request.param, report, (out / f"eval3D_iou{request.param}.log").read_text()


def test_ab3dmot_published_table(ab3dmot):
    thr, report, _ = ab3dmot
    for cls, (samota, mota, motp, ids, frag, fp, fn) in PUBLISHED[thr].items():
        r = report.per_class[cls]
        assert 100 * r.samota == pytest.approx(samota, abs=0.005)
        assert 100 * r.best.mota == pytest.approx(mota, abs=0.005)
        assert 100 * r.best.motp == pytest.approx(motp, abs=0.005)
        assert (r.best.id_switches, r.best.fragmentations, r.best.fp, r.best.fn) == (ids, frag, fp, fn)
    o = report.overall
    samota, mota, motp, ids, frag, fp, fn = PUBLISHED_OVERALL[thr]
    assert 100 * o["samota"] == pytest.approx(samota, abs=0.05)
    assert 100 * o["mota"] == pytest.approx(mota, abs=0.05)
    assert 100 * o["motp"] == pytest.approx(motp, abs=0.05)
    assert (o["id_switches"], o["fragmentations"], o["fp"], o["fn"]) == (ids, frag, fp, fn)


def test_ab3dmot_every_logged_pass(ab3dmot):
    """Every per-threshold row and the sAMOTA/AMOTA/AMOTP line of AB3DMOT's own evaluation log, digit for digit."""
    _, report, log = ab3dmot
    parts = re.split(r"Evaluate Object Class: (\w+)", log)[1:]
    assert len(parts) == 6
    for cls, body in zip(parts[::2], parts[1::2], strict=True):
        r = report.per_class[cls.lower()]
        rows = re.findall(r"confidence threshold ([-\d.]+), recall ([\d.]+)=+\n.*\n([^\n]+)", body)
        assert len(rows) == len(r.curve) > 30
        for (thr, rec, line), c in zip(rows, r.curve, strict=True):
            assert (f"{c.threshold:f}", f"{c.recall_target:f}") == (thr, rec)
            ours = [c.smota, c.mota, c.motp, c.mt, c.ml, c.id_switches, c.fragmentations, c.f1, c.precision, c.recall]
            expected = line.split()
            assert [f"{v:.4f}" if isinstance(v, float) else str(v) for v in ours] == expected[:10]
            assert [str(c.tp), str(c.fp), str(c.fn)] == expected[11:]
        averages = re.search(r"sAMOTA  AMOTA  AMOTP \n([\d. ]+)\n", body).group(1).split()
        assert [f"{r.samota:.4f}", f"{r.amota:.4f}", f"{r.amotp:.4f}"] == averages


def test_stable_means_ignore_rounding_steps_the_reference_rule_does_not(shared_data):
    """AB3DMOT's released val cyclists with every score moved by about one rounding step: with per-track means computed
    once sAMOTA stays the same; the reference's per-pass re-averaging moves it (docs/tracking.md)."""
    from dataclasses import replace

    from perception.data.kitti_format import read_seqmap, read_tracking_labels
    from simval.metrics.kitti_eval import kitti_mot_sequence
    from simval.metrics.tracking import evaluate_amota

    kt = shared_data / "kitti_tracking"
    out = kt / "ab3dmot_reference_output" / "tracks_pointrcnn_val_H1"
    seqs = [
        kitti_mot_sequence(
            read_tracking_labels(kt / "label_02" / f"{n}.txt"), read_tracking_labels(out / f"{n}.txt"), "cyclist", nf
        )
        for n, nf in read_seqmap(kt / "evaluate_tracking.seqmap.val")
    ]
    stable, reference = [], []
    for step in (0.0, 1.0, -1.0):
        moved = [replace(s, trk_score=s.trk_score * (1.0 + step * 2.0**-52)) for s in seqs]
        stable.append(evaluate_amota(moved, stable_means=True).samota)
        reference.append(evaluate_amota(moved).samota)
    assert reference[0] == pytest.approx(0.9378, abs=5e-5)  # the published row
    assert stable[1] == stable[0] == stable[2] > reference[0]
    assert max(abs(r - reference[0]) for r in reference[1:]) > 0.005


def _tud_frames(folder):
    gt = read_motchallenge(folder / "gt.txt")
    dt = read_motchallenge(folder / "test.txt")
    out = []
    for f in np.union1d(gt.frame, dt.frame):
        g, h = gt.frame == f, dt.frame == f
        dist = 1.0 - box_iou_2d(gt.xyxy[g], dt.xyxy[h])
        dist[dist > 0.5] = np.nan  # motmetrics' iou_matrix(max_iou=0.5)
        out.append(FrameMatchInput(gt.track_id[g], dt.track_id[h], dist))
    return out


def test_motmetrics_tud(shared_data):
    root = shared_data / "motmetrics_tud"
    expected = json.loads((root / "expected_motmetrics_1.4.0.json").read_text())
    total = None
    for name in ("TUD-Campus", "TUD-Stadtmitte", "OVERALL"):
        if name == "OVERALL":
            counts = total
        else:
            counts = clear_mot(_tud_frames(root / name))
            total = counts if total is None else total + counts
        got = counts.as_dict()
        for column, value in zip(expected["columns"], expected[name], strict=True):
            assert got[column] == pytest.approx(value, abs=1e-3), (name, column)


# HOTA of the same TUD files computed by TrackEval's HOTA class (trackeval 1.3.0 from PyPI; IoU similarity of the
# MOTChallenge boxes, alpha 0.05..0.95). TrackEval is not a dependency (it pulls a GUI OpenCV build); the figures
# below were produced with it on these files.
TRACKEVAL_HOTA = {
    "TUD-Campus": {"hota": 0.3913974378, "deta": 0.4180470301, "assa": 0.3691206812, "loca": 0.7700522270},
    "TUD-Stadtmitte": {"hota": 0.3978490170, "deta": 0.3922675724, "assa": 0.4088407518, "loca": 0.7375211772},
}


def _tud_hota_frames(folder):
    gt = read_motchallenge(folder / "gt.txt")
    dt = read_motchallenge(folder / "test.txt")
    full = []
    for f in np.union1d(gt.frame, dt.frame):
        g, h = gt.frame == f, dt.frame == f
        full.append(FrameMatchInput(gt.track_id[g], dt.track_id[h], box_iou_2d(gt.xyxy[g], dt.xyxy[h])))
    return full


def test_hota_matches_trackeval_on_tud(shared_data):
    from simval.metrics.tracking import hota

    root = shared_data / "motmetrics_tud"
    for name, expected in TRACKEVAL_HOTA.items():
        assert hota(_tud_hota_frames(root / name)).as_dict() == pytest.approx(expected, abs=1e-9), name


# TrackEval's combined LocA of the two TUD sequences (its ``combine_sequences``), given to 5 decimals. Some alphas
# have no true positive in either sequence; TrackEval clamps the weighted LocA sum and TP there at 1e-10 (LocA 1).
TRACKEVAL_TUD_COMBINED_LOCA = 0.73248


def test_hota_sequences_combine_as_trackeval_on_tud(shared_data):
    from simval.metrics.tracking import hota

    root = shared_data / "motmetrics_tud"
    campus, stadtmitte = (hota(_tud_hota_frames(root / name)) for name in TRACKEVAL_HOTA)
    both = campus + stadtmitte
    assert (both.tp == 0).any()  # the case the clamp is for
    assert both.loca == pytest.approx(TRACKEVAL_TUD_COMBINED_LOCA, abs=5e-6)  # was 0.67985: 1/19 low
