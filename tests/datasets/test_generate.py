"""Generation of the smoke suite: identical hashes whatever the worker count, resume, manifest, suite errors."""

import json
import math

import numpy as np
import pytest

from perception.data.native import NativeSequence, open_dataset
from simval.datasets.generate import GenerateConfig, RouteFollower, generate
from simval.datasets.suites import draw_sequence, load_suite, parse_suite
from simval.world.world import World

FRAMES = 3


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen1")
    return out, generate(GenerateConfig("smoke", out, sequences=2, frames=FRAMES, seed=5, workers=1), progress=False)


def test_same_hashes_with_one_and_two_workers(one_worker, tmp_path):
    _, m1 = one_worker
    m2 = generate(GenerateConfig("smoke", tmp_path, sequences=2, frames=FRAMES, seed=5, workers=2), progress=False)
    assert [s["name"] for s in m1["sequences"]] == ["smoke_0000", "smoke_0001"]
    for a, b in zip(m1["sequences"], m2["sequences"], strict=True):
        assert a["spec"] == b["spec"]
        assert a["arrays"] == b["arrays"]
        assert a["files"] == b["files"]


def test_generated_sequences_hold_sensor_data_and_truth(one_worker):
    out, manifest = one_worker
    assert manifest["software"]["mujoco"] and manifest["gl_renderer"]
    seqs = open_dataset(out)
    assert len(seqs) == 2
    for seq in seqs:
        seq.verify()
        assert len(seq) == FRAMES
        frame, truth = seq[FRAMES - 1]
        assert frame.points.shape[1] == 5 and len(frame.points) > 1000
        assert frame.images[0].shape == (480, 640, 3)
        assert len(truth) >= 2 and truth.num_points.sum() > 0
        # boxes in the ego frame are the world boxes seen from the ego pose
        inv = np.linalg.inv(frame.ego_pose)
        centres = truth.boxes_world[:, :3] @ inv[:3, :3].T + inv[:3, 3]
        np.testing.assert_allclose(centres, truth.boxes[:, :3], atol=1e-9)
        # the robot moves along its route between frames
        first, _ = seq[0]
        assert np.linalg.norm(frame.ego_pose[:2, 3] - first.ego_pose[:2, 3]) > 0.05
        assert frame.timestamp - first.timestamp == pytest.approx(0.1 * (FRAMES - 1))
    # manifest hashes are those of the files on disk
    entry = manifest["sequences"][0]
    done = json.loads((out / entry["name"] / "done.json").read_text())
    assert done["files"] == entry["files"]


def test_resume_generates_only_what_is_missing(one_worker, tmp_path):
    import shutil

    src, m1 = one_worker
    # an interrupted run: sequence 0 complete, sequence 1 half-written
    shutil.copytree(src / "smoke_0000", tmp_path / "smoke_0000")
    shutil.copy(src / "run.json", tmp_path / "run.json")
    first = tmp_path / "smoke_0000" / "done.json"
    stamp = first.stat().st_mtime_ns
    partial = tmp_path / ".smoke_0001.partial"
    (partial / "lidar").mkdir(parents=True)
    (partial / "lidar" / "000000.bin").write_bytes(b"\0" * 7)
    m = generate(GenerateConfig("smoke", tmp_path, sequences=2, frames=FRAMES, seed=5), progress=False)
    assert first.stat().st_mtime_ns == stamp  # not regenerated
    assert not partial.exists()
    assert [s["arrays"] for s in m["sequences"]] == [s["arrays"] for s in m1["sequences"]]
    NativeSequence(tmp_path / "smoke_0001").verify()
    with pytest.raises(ValueError, match="seed = 5, this one has 6"):
        generate(GenerateConfig("smoke", tmp_path, sequences=2, frames=FRAMES, seed=6), progress=False)


def test_sequences_depend_on_seed_and_index_only():
    suite = load_suite("smoke")
    a, b = draw_sequence(suite, 1, 3), draw_sequence(suite, 1, 3)
    assert a == b and a.scenario == b.scenario
    assert draw_sequence(suite, 0, 3).world_seed != a.world_seed
    assert draw_sequence(suite, 1, 4).world_seed != a.world_seed


def test_every_suite_loads_and_draws():
    for name in ("default", "crowd", "street", "corridor", "night", "miscalibrated", "smoke"):
        suite = load_suite(name)
        for i in range(3):
            spec = draw_sequence(suite, i, 0)
            scenario = spec.scenario_obj()
            assert scenario.num_agents > 0
            rig = spec.rig_config()
            assert rig.camera.lighting.name == spec.lighting
            if i < 2:  # the drawn scenario builds a world (spawn regions leave room, paths are valid)
                world = World(scenario)
                world.step(0.3)
                assert len(world.truth()) == scenario.num_agents
    night = draw_sequence(load_suite("night"), 0, 0)
    assert night.lighting == "night"
    mis = draw_sequence(load_suite("miscalibrated"), 0, 0)
    assert 0 < max(abs(v) for v in mis.calib_rotation_deg) <= 2.0
    assert 0 < max(abs(v) for v in mis.calib_translation_m) <= 0.08


def test_suite_errors_name_file_and_field():
    good = {
        "templates": [
            {
                "map": "campus",
                "routes": [[[0.0, 0.0], [5.0, 0.0]]],
                "agents": [{"class": "pedestrian", "count": [1, 2], "spawn": {"center": [0, 0], "size": [4, 4]}}],
            }
        ]
    }
    parse_suite(good, "s.toml", "s")
    const = json.loads(json.dumps(good))
    const["templates"][0]["lidar_range_sigma"] = 0.05  # a number is a constant range
    assert parse_suite(const, "s.toml", "s").templates[0].lidar_range_sigma.lo == 0.05
    bad = json.loads(json.dumps(good))
    bad["templates"][0]["lighting"] = ["dusk"]
    with pytest.raises(ValueError, match=r"s\.toml: templates\[0\]\.lighting"):
        parse_suite(bad, "s.toml", "s")
    bad = json.loads(json.dumps(good))
    bad["templates"][0]["agents"][0]["count"] = [3, 1]
    with pytest.raises(ValueError, match=r"templates\[0\]\.agents\[0\]\.count"):
        parse_suite(bad, "s.toml", "s")
    bad = json.loads(json.dumps(good))
    bad["templates"][0]["agents"][0]["class"] = "horse"
    with pytest.raises(ValueError, match="horse"):
        parse_suite(bad, "s.toml", "s")
    bad = json.loads(json.dumps(good))
    bad["templates"][0]["robot_sped"] = [1, 2]
    with pytest.raises(ValueError, match="robot_sped"):
        parse_suite(bad, "s.toml", "s")
    with pytest.raises(ValueError, match="unknown suite 'nope'; available: corridor"):
        load_suite("nope")


def test_route_follower_reaches_the_end():
    f = RouteFollower(((0.0, 0.0), (5.0, 0.0), (5.0, 5.0)), speed=1.0)
    x, y, yaw = 0.0, 0.0, 0.0
    for _ in range(400):
        v, w = f.command(x, y, yaw)
        x, y, yaw = x + 0.05 * v * math.cos(yaw), y + 0.05 * v * math.sin(yaw), yaw + 0.05 * w
    assert math.dist((x, y), (5.0, 5.0)) < 0.6
    assert f.command(5.0, 5.0, 0.0) == (0.0, 0.0)


def test_cli_reports_bad_suite(capsys, tmp_path):
    from simval.cli import main

    assert main(["generate", "--suite", "nope", "--out", str(tmp_path)]) == 2
    assert "unknown suite 'nope'" in capsys.readouterr().err


def test_summary_and_kitti_export_of_a_run(one_worker, tmp_path):
    from perception.core.boxes import wrap_angle
    from perception.data.kitti_format import cam_to_lidar_boxes, read_calib, read_tracking_labels
    from simval.commands.generate import BOX2D_CHOICES
    from simval.datasets.export import export_kitti
    from simval.datasets.summary import summarize
    from simval.io.kitti_export import Box2D, KittiExportConfig, camera_objects

    assert BOX2D_CHOICES == tuple(b.value for b in Box2D)  # the CLI's choices are the export's
    out, _ = one_worker
    s = summarize(out)
    assert s["sequences"] == 2 and s["frames"] == 2 * FRAMES and s["bytes"] > 0
    assert s["objects"]["Pedestrian"] >= 2 * FRAMES
    assert export_kitti(out, tmp_path) == 2 * FRAMES
    seq = open_dataset(out)[1]
    calib = read_calib(tmp_path / "tracking" / "calib" / "0001.txt")
    labels = read_tracking_labels(tmp_path / "tracking" / "label_02" / "0001.txt")
    pixel_boxes = 0
    for f in range(FRAMES):
        frame, truth = seq[f]
        rows = labels.select(labels.frame == f)
        kept = camera_objects(truth, frame.cameras[0]).index
        np.testing.assert_array_equal(rows.track_id, truth.track_ids[kept])
        # 2-D boxes: the visible pixels' extent, inside the silhouette of the 3-D box (the agents fit their boxes)
        sil = camera_objects(truth, frame.cameras[0], KittiExportConfig(box2d=Box2D.SILHOUETTE)).bbox2d
        px = truth.bbox2d[kept]
        has = np.isfinite(px).all(axis=1)
        np.testing.assert_array_equal(rows.bbox2d[has], px[has])
        np.testing.assert_array_equal(rows.bbox2d[~has], sil[~has])
        assert np.all(px[has, :2] >= sil[has, :2] - 1.0) and np.all(px[has, 2:] <= sil[has, 2:] + 1.0)
        pixel_boxes += int(has.sum())
        boxes = cam_to_lidar_boxes(rows.boxes_cam, calib)
        np.testing.assert_allclose(boxes[:, :6], truth.boxes[kept, :6], atol=1e-4)
        assert np.abs(wrap_angle(boxes[:, 6] - truth.boxes[kept, 6])).max(initial=0) < 1e-4
    assert pixel_boxes >= FRAMES


def test_exported_tracking_labels_score_perfectly_against_themselves(one_worker, tmp_path):
    """The export is consumable by the project's KITTI tracking scorer (simval score)."""
    from perception.data.kitti_format import read_tracking_labels, write_tracking_labels
    from simval.cli import main
    from simval.datasets.export import export_kitti

    out, _ = one_worker
    export_kitti(out, tmp_path / "kitti")
    pred = tmp_path / "pred"
    pred.mkdir()
    for f in sorted((tmp_path / "kitti" / "tracking" / "label_02").glob("*.txt")):
        labels = read_tracking_labels(f)
        labels.score = np.ones(len(labels))
        write_tracking_labels(pred / f.name, labels)
    report = tmp_path / "score.json"
    truth = tmp_path / "kitti" / "tracking" / "label_02"
    assert main(["score", "--truth", str(truth), "--pred", str(pred), "--json", str(report)]) == 0
    ped = json.loads(report.read_text())["tracking"]["per_class"]["pedestrian"]
    assert ped["tp"] > 0 and ped["fp"] == 0 and ped["fn"] == 0 and ped["id_switches"] == 0
    assert ped["mota"] == pytest.approx(1.0)  # a fraction (the table prints percent)


def test_killed_run_resumes_to_the_same_files(one_worker, tmp_path):
    """A generation process killed (SIGKILL) after its first sequence: the rerun completes it with identical hashes."""
    import subprocess
    import sys
    import time

    _, reference = one_worker
    cmd = [
        sys.executable,
        "-m",
        "simval.cli",
        "generate",
        "--suite",
        "smoke",
        "--out",
        str(tmp_path),
        "--sequences",
        "2",
        "--frames",
        str(FRAMES),
        "--seed",
        "5",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while not (tmp_path / "smoke_0000" / "done.json").exists():
            assert proc.poll() is None and time.monotonic() < deadline, "generation ended before the first sequence"
            time.sleep(0.05)
    finally:
        proc.kill()
        proc.wait()
    assert not (tmp_path / "manifest.json").exists()  # written only at the end of a run
    m = generate(GenerateConfig("smoke", tmp_path, sequences=2, frames=FRAMES, seed=5), progress=False)
    assert [s["arrays"] for s in m["sequences"]] == [s["arrays"] for s in reference["sequences"]]
    assert [s["files"] for s in m["sequences"]] == [s["files"] for s in reference["sequences"]]
    assert not list(tmp_path.glob(".*partial"))


def test_resume_regenerates_a_damaged_sequence_and_readers_reject_corrupt_images(one_worker, tmp_path, capsys):
    import shutil

    src, m1 = one_worker
    for name in ("smoke_0000", "smoke_0001"):
        shutil.copytree(src / name, tmp_path / name)
    shutil.copy(src / "run.json", tmp_path / "run.json")
    # a JPEG damaged in the middle: it still decodes (libjpeg only warns), so only a hash or a strict decode sees it
    jpg = sorted((tmp_path / "smoke_0001" / "image_0").glob("*.jpg"))[0]
    raw = bytearray(jpg.read_bytes())
    raw[len(raw) // 2 : len(raw) // 2 + 40] = bytes(b ^ 0x5A for b in raw[len(raw) // 2 : len(raw) // 2 + 40])
    jpg.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match=rf"{jpg.name}: corrupt image data \(Corrupt JPEG data"):
        NativeSequence(tmp_path / "smoke_0001").images(0)
    untouched = (tmp_path / "smoke_0000" / "done.json").stat().st_mtime_ns
    m = generate(GenerateConfig("smoke", tmp_path, sequences=2, frames=FRAMES, seed=5), progress=False)
    assert "smoke_0001 is damaged and will be generated again" in capsys.readouterr().err
    assert (tmp_path / "smoke_0000" / "done.json").stat().st_mtime_ns == untouched
    assert [s["files"] for s in m["sequences"]] == [s["files"] for s in m1["sequences"]]  # byte-identical again
    NativeSequence(tmp_path / "smoke_0001").images(0)
    # with verification off a damaged sequence is trusted as it is
    jpg.write_bytes(bytes(raw))
    generate(GenerateConfig("smoke", tmp_path, sequences=2, frames=FRAMES, seed=5, verify=False), progress=False)
    assert jpg.read_bytes() == bytes(raw)


def test_template_sensors_table_reaches_every_sequence_under_the_drawn_noise():
    """A template's [templates.sensors] table (the effects suite: every effect on) is the base of each drawn
    sequence's rig, with the drawn noise, lighting and seed on top; a bad key names the suite file and the key."""
    effects, default = load_suite("effects"), load_suite("default")
    for i in range(3):
        a, b = draw_sequence(effects, i, 7, 5), draw_sequence(default, i, 7, 5)
        assert a.world_seed == b.world_seed and a.scenario == b.scenario  # the same worlds
        ra, rb = a.rig_config(), b.rig_config()
        assert len(ra.effects_on()) == 11 and rb.effects_on() == []
        assert ra.without_effects() == rb  # only the effects differ
    good = {
        "templates": [
            {
                "map": "campus",
                "routes": [[[0.0, 0.0], [5.0, 0.0]]],
                "sensors": {"lidar": {"rain_mm_h": 5.0}},
            }
        ]
    }
    assert draw_sequence(parse_suite(good, "s.toml", "s"), 0, 1, 2).rig_config().lidar.weather.rain_mm_h == 5.0
    good["templates"][0]["sensors"] = {"lidar": {"rain_mm_hr": 5.0}}
    with pytest.raises(ValueError, match=r"s\.toml: templates\[0\]\.sensors.*rain_mm_hr"):
        parse_suite(good, "s.toml", "s")
