"""Synthetic frames for tests and benchmarks: a 16-beam LiDAR sweep (RS-LiDAR-16 pattern) over a ground plane with
box-shaped agents, and a camera image in which the agents are painted. Deterministic from a numpy Generator."""

from __future__ import annotations

import numpy as np

from perception.core.boxes import corners_3d, points_in_boxes
from perception.core.classes import ObjectClass
from perception.core.types import CameraCalib, Frame, Truth

SIZES = {  # l, w, h in metres
    ObjectClass.PEDESTRIAN: (0.6, 0.6, 1.7),
    ObjectClass.CAR: (4.0, 1.8, 1.5),
    ObjectClass.CYCLIST: (1.8, 0.6, 1.7),
}
LIDAR_HEIGHT = 1.0  # m above the ground
COLOURS = {ObjectClass.PEDESTRIAN: (220, 40, 40), ObjectClass.CAR: (40, 40, 220), ObjectClass.CYCLIST: (40, 200, 40)}


def default_camera(height: int = 480, width: int = 640) -> CameraCalib:
    """A forward camera at the LiDAR (D435i-like intrinsics scaled to the image size)."""
    s = width / 640.0
    k = np.array([[586.78 * s, 0, 330.95 * s], [0, 586.32 * s, 247.79 * height / 480], [0, 0, 1]])
    l2c = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], dtype=np.float64)
    return CameraCalib(intrinsics=k, lidar2cam=l2c, width=width, height=height)


def _ray_box(origin: np.ndarray, dirs: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(R, 3) unit rays from one origin, (N, 7) boxes -> (R,) nearest hit distance (inf when none)."""
    best = np.full(len(dirs), np.inf)
    for b in boxes:
        c, s = np.cos(b[6]), np.sin(b[6])
        rot = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])  # world -> box
        o = rot @ (origin - b[:3])
        d = dirs @ rot.T
        half = b[3:6] / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-half - o) / d
            t2 = (half - o) / d
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (tmax >= tmin) & (tmax > 0)
        t = np.where(tmin > 0, tmin, tmax)
        best = np.where(hit & (t < best), t, best)
    return best


def lidar_sweep(boxes: np.ndarray, rng: np.random.Generator, azimuth_step_deg: float = 0.2) -> np.ndarray:
    """16 channels -15..+15 deg, 360 deg -> (P, 5) [x, y, z, intensity, t_offset] hits within 40 m."""
    elev = np.deg2rad(np.arange(-15, 16, 2))
    az = np.deg2rad(np.arange(0, 360, azimuth_step_deg))
    ee, aa = np.meshgrid(elev, az, indexing="ij")
    dirs = np.stack([np.cos(ee) * np.cos(aa), np.cos(ee) * np.sin(aa), np.sin(ee)], -1).reshape(-1, 3)
    t_off = (aa.reshape(-1) / (2 * np.pi)) * 0.1
    origin = np.zeros(3)
    with np.errstate(divide="ignore"):
        t_ground = np.where(dirs[:, 2] < 0, -LIDAR_HEIGHT / dirs[:, 2], np.inf)
    t_box = _ray_box(origin, dirs, boxes) if len(boxes) else np.full(len(dirs), np.inf)
    t = np.minimum(t_ground, t_box)
    keep = t < 40.0
    t = t[keep] + rng.normal(0, 0.02, keep.sum())
    pts = dirs[keep] * t[:, None]
    intensity = np.where(t_box[keep] < t_ground[keep], 0.6, 0.2) + rng.uniform(0, 0.1, keep.sum())
    return np.concatenate([pts, intensity[:, None], t_off[keep, None]], 1).astype(np.float32)


def paint_boxes(image: np.ndarray, cam: CameraCalib, boxes: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Fill the image-plane hull of each box (far to near) with its class colour."""
    import cv2

    out = image.copy()
    order = np.argsort(-np.hypot(boxes[:, 0], boxes[:, 1]))
    for i in order:
        cor = corners_3d(boxes[i : i + 1])[0]
        hom = np.concatenate([cor, np.ones((8, 1))], 1) @ cam.lidar2img.T
        if np.any(hom[:, 2] <= 0.1):
            continue
        uv = (hom[:, :2] / hom[:, 2:3]).astype(np.int32)
        cv2.fillConvexPoly(out, cv2.convexHull(uv), COLOURS[ObjectClass(int(labels[i]))])
    return out


def synthetic_frame(
    rng: np.random.Generator,
    point_range: tuple[float, ...] = (0.0, -9.6, -1.4, 14.4, 9.6, 4.0),
    num_agents: int = 6,
    image_hw: tuple[int, int] = (480, 640),
    num_cameras: int = 1,
    classes: tuple[ObjectClass, ...] = (ObjectClass.PEDESTRIAN, ObjectClass.CYCLIST),
    azimuth_step_deg: float = 0.2,
) -> tuple[Frame, Truth]:
    """Agents placed without BEV overlap inside the range (x >= 2 m), standing on the ground."""
    boxes, labels = [], []
    tries = 0
    while len(boxes) < num_agents and tries < 200:
        tries += 1
        cls = classes[int(rng.integers(len(classes)))]
        l, w, h = SIZES[cls]
        x = rng.uniform(max(point_range[0], 2.0) + l, point_range[3] - l)
        y = rng.uniform(point_range[1] + l, point_range[4] - l)
        box = np.array([x, y, -LIDAR_HEIGHT + h / 2, l, w, h, rng.uniform(-np.pi, np.pi)])
        if boxes:
            others = np.array(boxes)
            if np.any(np.hypot(others[:, 0] - x, others[:, 1] - y) < (others[:, 3] + l) / 2 + 0.3):
                continue
        boxes.append(box)
        labels.append(int(cls))
    boxes_a = np.array(boxes).reshape(-1, 7)
    labels_a = np.array(labels, dtype=np.int64)
    points = lidar_sweep(boxes_a, rng, azimuth_step_deg)
    h, w = image_hw
    images, cams = [], []
    for j in range(num_cameras):
        cam = default_camera(h, w)
        yaw = 2 * np.pi * j / num_cameras
        rz = np.eye(4)
        rz[:2, :2] = [[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]]
        cam = CameraCalib(cam.intrinsics, cam.lidar2cam @ rz, w, h)
        sky = np.zeros((h, w, 3), np.uint8)
        sky[: h // 2] = (150, 180, 210)
        sky[h // 2 :] = (90, 90, 80)
        images.append(paint_boxes(sky, cam, boxes_a, labels_a))
        cams.append(cam)
    inside = points_in_boxes(points, boxes_a).sum(0) if len(boxes_a) else np.zeros(0, np.int64)
    truth = Truth(boxes=boxes_a, labels=labels_a, track_ids=np.arange(len(boxes_a)), num_points=inside)
    return Frame(points=points, images=images, cameras=cams), truth
