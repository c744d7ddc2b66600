"""Real frames through the loaders and the matching configs: shapes and finite outputs."""

import dataclasses

import numpy as np
import torch

from perception.core.boxes import points_in_boxes
from perception.data.kitti import load_kitti_object
from perception.data.nuscenes_sample import load_nuscenes_sample
from perception.detection.config import ImageConfig, VoxelConfig, nuscenes, wheelchair_cpu
from perception.detection.detector import Detector, TrainBatch
from perception.detection.inputs import frames_to_inputs

NUSC = "lidar_samples_mmdet3d/nuscenes/n015-2018-07-24-11-22-45+0800.pkl"
KITTI = "kitti_object_samples/kitti_object_vis"


def _project(cam, pts):
    hom = np.concatenate([pts, np.ones((len(pts), 1))], 1) @ cam.lidar2img.T
    return hom[:, :2] / hom[:, 2:3], hom[:, 2]


def test_nuscenes_loader(shared_data):
    frame, truth = load_nuscenes_sample(shared_data / NUSC)
    assert frame.points.shape == (34688, 5) and len(frame.images) == 6
    assert all(img.shape == (900, 1600, 3) for img in frame.images)
    assert len(truth) == 27 + 8 + 1  # valid pedestrians (3 of 30 are flagged invalid), cars, the bicycle
    # LiDAR points fall inside most boxes that have any (bottom-centre -> centre conversion)
    counts = points_in_boxes(frame.points, truth.boxes).sum(0)
    assert (counts > 0).sum() >= 0.5 * len(truth)


def test_kitti_loader_projects_labels_into_their_2d_boxes(shared_data):
    frame, truth = load_kitti_object(shared_data / KITTI, "000000")
    assert frame.points.shape[1] == 5 and len(truth) == 1 and truth.labels[0] == 0
    label = (shared_data / KITTI / "label_2" / "000000.txt").read_text().split()
    x1, y1, x2, y2 = (float(v) for v in label[4:8])
    uv, depth = _project(frame.cameras[0], truth.boxes[:, :3])
    assert depth[0] > 0 and x1 < uv[0, 0] < x2 and y1 < uv[0, 1] < y2
    assert points_in_boxes(frame.points, truth.boxes).sum() > 100


def test_kitti_frame_through_the_cpu_config(shared_data):
    frame, truth = load_kitti_object(shared_data / KITTI, "000000")
    cfg = dataclasses.replace(
        wheelchair_cpu(),
        voxel=dataclasses.replace(wheelchair_cpu().voxel, point_range=(0.0, -9.6, -2.4, 14.4, 9.6, 3.0)),
    ).validate()
    det = Detector(cfg, seed=0)
    inputs = frames_to_inputs([frame], cfg)
    assert inputs.images.shape == (1, 1, *cfg.image.image_hw, 3)
    out = det(frame)
    assert out.boxes.shape == (len(out), 7) and np.isfinite(out.boxes).all()
    loss = det.forward_train(TrainBatch.from_truths([frame], [truth]))["loss"]
    assert torch.isfinite(loss)


def test_nuscenes_frame_through_the_nuscenes_config(shared_data):
    frame, _ = load_nuscenes_sample(shared_data / NUSC)
    full = nuscenes()
    assert full.image.num_cameras == 6
    # the nuScenes setting (6 cameras, 360 deg range) at a test size: coarser voxels, smaller images and backbone
    cfg = dataclasses.replace(
        full,
        voxel=VoxelConfig(point_range=full.voxel.point_range, voxel_size=(0.15, 0.15, 0.4), max_points_per_voxel=10),
        image=ImageConfig(num_cameras=6, image_hw=(128, 224), depths=(1, 1, 1, 1), dims=(16, 32, 64, 128)),
        mme=dataclasses.replace(full.mme, i2l_down_scales=((2, 2, 2),), final_layers=0),
        decoder=dataclasses.replace(full.decoder, num_layers=2, num_queries=100),
        post=dataclasses.replace(full.post, top_k=50),
    ).validate()
    det = Detector(cfg, seed=0)
    m = det.model.eval()
    with torch.no_grad():
        inputs = frames_to_inputs([frame], cfg)
        assert inputs.lidar2img.shape == (1, 6, 4, 4)
        imgs = m.image_features(inputs)
        assert [tuple(i.shape) for i in imgs] == [(6, 128, 128 // s, 224 // s) for s in (8, 16, 32)]
        vox, coords = m.sparse_features(*m.voxel_features(inputs), 1)
        fv, fc, fi = m.fuse(vox, coords, imgs, inputs.lidar2img, 1)
        assert len(fv) >= len(vox) and torch.isfinite(fv).all()
        assert not torch.allclose(fi[1], imgs[1])  # patches of the six views were updated by the MME
    out = det(frame)
    assert len(out) == 50 and np.isfinite(out.boxes).all() and np.isfinite(out.scores).all()
