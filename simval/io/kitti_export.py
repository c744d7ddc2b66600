"""Export of (Frame, Truth) sequences to the KITTI object and KITTI tracking layouts.

So that KITTI tools (OpenPCDet, mmdetection3d, AB3DMOT, the KITTI devkits) read our data. The files read back through
``perception.data.kitti_format`` (the same readers used for the real KITTI data), which the tests check.

Object layout (one KITTI "frame" per (sequence, frame); ``mapping.txt`` says which)::

    OUT/velodyne/000000.bin   float32 (N, 4) x, y, z, intensity (the per-point time is dropped)
    OUT/image_2/000000.png    camera 0
    OUT/calib/000000.txt      P0..P3 (= [K | 0]), R0_rect (identity), Tr_velo_to_cam (our lidar2cam), Tr_imu_to_velo
    OUT/label_2/000000.txt    type trunc occ alpha x1 y1 x2 y2 h w l x y z ry
    OUT/ImageSets/train.txt   every frame id (OpenPCDet / mmdetection3d expect a split file)

Tracking layout (one KITTI sequence per native sequence)::

    OUT/velodyne/0000/000000.bin, OUT/image_02/0000/000000.png, OUT/calib/0000.txt,
    OUT/label_02/0000.txt (frame track_id type trunc occ alpha x1 y1 x2 y2 h w l x y z ry),
    OUT/oxts/0000.txt (poses as GPS/IMU packets; IMU = LiDAR frame)

Which objects (``camera_objects``): those whose box centre lies in front of the camera and whose silhouette (the
projected 3-D box) overlaps the image, the KITTI convention of labelling the camera's field of view. Of those, the
objects with fewer than ``KittiExportConfig.min_points`` LiDAR returns or farther than ``max_range`` become
``DontCare`` lines (the KITTI devkit's "regions in which objects have not been labeled, for example because they
have been too far away from the laser scanner"), or are left out (``Unseen.DROP``). DontCare lines carry the 2-D box
and the devkit's placeholders: ``-1 -1 -10`` for truncation, occlusion and alpha, and (h w l, x y z, ry) =
(-1 -1 -1, -1000 -1000 -1000, -10) in object labels, (-1000 -1000 -1000, -10 -1 -1, -1) and track id -1 in tracking
labels, as in KITTI's own files.

Fields: the 2-D box (``Box2D.VISIBLE``, the default) is the tight extent of the object's visible pixels in the image,
``Truth.bbox2d`` from the rig's segmentation renders (first and last pixel column and row; cut by occluders and by
the image border, as KITTI's annotators drew boxes around what they saw). Objects in view with no visible pixel
(hidden behind a wall, yet seen by the LiDAR) and truth written before the field existed take the silhouette box,
the latter with a warning. ``Box2D.SILHOUETTE`` is the extent of the 3-D box's silhouette inside the image: the box
cut at the camera's near plane, projected, and cut at the image border ([0, W-1] x [0, H-1], the pixel centres of
the border pixels, as KITTI clips). ``Box2D.PROJECTED`` gives the extent of the 8 projected corners clipped to the
image. All three are in the pinhole image: with lens distortion on (``CameraCalib.distortion``), map them through
the distortion model as the image was. Truncation is the fraction of the silhouette's area
outside the image (KITTI: "truncated refers to the object leaving image boundaries"; ``box_truncation``, the
definition ``Truth.truncation`` uses too: where the truth has it, it is taken from there), a float in [0, 1] in object
labels and binned to 0 (< ``TRUNCATION_LEVELS[0]``), 1 (< ``TRUNCATION_LEVELS[1]``) or 2 in tracking labels.
Occlusion is ``Truth.occlusion``: the visible fraction of the agent's pixels in camera 0 (visibility truth) binned
to 0 / 1 / 2, and 3 (KITTI's "unknown") when the truth has no occlusion levels. ``alpha = ry - atan2(x, z)``.
Our camera frame is already rectified, so R0_rect is identity and P2 = [K | 0].

Every float is written as its shortest exact decimal (``repr``), so a file reads back to the same doubles.
Tracker output (``write_tracking_output``, 18 columns: the tracking label columns and a score) is written the same
way, so re-scoring the file reproduces the in-memory evaluation bit for bit: the AB3DMOT evaluation thresholds at
the per-track mean scores themselves, and rounding moves it: written with six decimals, AB3DMOT's sequence 0015
cyclists with probability scores score 98.57 sAMOTA in memory, 64.80 re-read (``write_tracking_labels`` also writes
shortest exact decimals now).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np

from perception.core.boxes import corners_3d, wrap_angle
from perception.core.classes import CLASS_NAMES
from perception.core.types import CameraCalib, Frame, Truth
from perception.data.kitti_format import EARTH_RADIUS, KittiCalib, KittiLabels, lidar_to_cam_boxes
from simval.io.native import atomic_write, encode_image

MIN_DEPTH = 0.1  # m, the camera's near plane: the part of a box closer than this is cut off before projection
OXTS_ORIGIN = (49.011, 8.4165, 112.0)  # lat (deg), lon (deg), alt (m) of the first pose (Karlsruhe, as KITTI)
# truncated fraction below which a tracking label is level 0, 1 (else 2): on KITTI's tracking ground truth (21
# training sequences, 47,247 objects) these reproduce its levels for 96.4% of the objects (0.1 / 0.5: 88.6%)
TRUNCATION_LEVELS = (0.5, 0.95)
UNKNOWN_OCCLUSION = 3  # KITTI's occlusion level "unknown"
BOX_EDGES = np.array([(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)])
# DontCare placeholders, columns (truncation, occlusion, alpha, h, w, l, x, y, z, ry), as in KITTI's files
DONTCARE_OBJECT = (-1.0, -1, -10.0, -1.0, -1.0, -1.0, -1000.0, -1000.0, -1000.0, -10.0)
DONTCARE_TRACKING = (-1.0, -1, -10.0, -1000.0, -1000.0, -1000.0, -10.0, -1.0, -1.0, -1.0)


class Unseen(Enum):
    """What the objects in view that are not labelled (no LiDAR return, out of range) become."""

    DONTCARE = "dontcare"  # a DontCare line over their 2-D box
    DROP = "drop"  # nothing


class Box2D(Enum):
    """Which 2-D box a label gets."""

    VISIBLE = "visible"  # the tight extent of the object's visible pixels (Truth.bbox2d, the segmentation render)
    SILHOUETTE = "silhouette"  # the silhouette of the 3-D box in front of the camera, cut at the image border
    PROJECTED = "projected"  # the extent of the 8 projected corners, clipped to the image


@dataclass(frozen=True)
class KittiExportConfig:
    min_points: int = 1  # LiDAR returns an object needs to be labelled
    # m, horizontal distance from the LiDAR beyond which objects are not labelled: at 50 m the 16-beam sensor's 2 deg
    # between rings is 1.75 m, more than a pedestrian's height, so an object there gets one ring at most
    max_range: float = 50.0
    unseen: Unseen = Unseen.DONTCARE
    box2d: Box2D = Box2D.VISIBLE

    def __post_init__(self) -> None:
        for name, kind in (("unseen", Unseen), ("box2d", Box2D)):
            value = getattr(self, name)
            if not isinstance(value, kind):
                try:
                    object.__setattr__(self, name, kind(value))
                except ValueError:
                    choices = ", ".join(repr(k.value) for k in kind)
                    raise ValueError(f"KittiExportConfig.{name}: expected one of {choices}, got {value!r}") from None
        if self.min_points < 0:
            raise ValueError(f"KittiExportConfig.min_points: must be >= 0, got {self.min_points}")
        if not self.max_range > 0:
            raise ValueError(f"KittiExportConfig.max_range: must be > 0 m, got {self.max_range}")


@dataclass(frozen=True)
class CameraObjects:
    """Objects of one frame inside the camera's view, in KITTI terms."""

    index: np.ndarray  # (M,) rows of the Truth they come from
    labelled: np.ndarray  # (M,) bool: an ordinary label; False: DontCare
    boxes_cam: np.ndarray  # (M, 7) [x, y, z, h, w, l, ry] camera frame, bottom centre
    bbox2d: np.ndarray  # (M, 4) [x1, y1, x2, y2] pixels, inside the image
    truncation: np.ndarray  # (M,) in [0, 1]: fraction of the silhouette outside the image
    alpha: np.ndarray  # (M,) rad


# ---------------------------------------------------------------------------------------------------------------------
# silhouettes: convex polygons in the image


def convex_hull(points: np.ndarray) -> np.ndarray:
    """(P, 2) points -> (H, 2) their convex hull, counter-clockwise (Andrew's monotone chain)."""
    pts = np.unique(np.asarray(points, dtype=np.float64), axis=0)  # sorted by x, then y
    if len(pts) < 3:
        return pts

    def turns_left(o, a, b) -> bool:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]) > 0

    def half(seq) -> list:
        out: list = []
        for p in seq:
            while len(out) >= 2 and not turns_left(out[-2], out[-1], p):
                out.pop()
            out.append(p)
        return out[:-1]

    return np.array(half(pts) + half(pts[::-1]))


def clip_polygon(poly: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """A convex polygon (P, 2) cut to the rectangle [x0, x1] x [y0, y1] (Sutherland-Hodgman); (0, 2) if outside."""
    out = np.asarray(poly, dtype=np.float64)
    for axis, bound, keep_below in ((0, x0, False), (0, x1, True), (1, y0, False), (1, y1, True)):
        if not len(out):
            break
        d = out[:, axis] - bound
        inside = d <= 0 if keep_below else d >= 0
        res = []
        for i in range(len(out)):
            j = (i + 1) % len(out)
            if inside[i]:
                res.append(out[i])
            if inside[i] != inside[j]:
                p = out[i] + d[i] / (d[i] - d[j]) * (out[j] - out[i])
                p[axis] = bound  # exactly on the border
                res.append(p)
        out = np.array(res).reshape(-1, 2)
    return out


def polygon_area(poly: np.ndarray) -> float:
    """Area of a simple polygon (P, 2) (shoelace)."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def front_vertices(corners_cam: np.ndarray, near: float = MIN_DEPTH) -> np.ndarray:
    """(8, 3) box corners in the camera frame -> the vertices of the box's part with z >= ``near``: the corners in
    front and the points where the box's edges cross the plane z = near. (0, 3) if the box is behind it."""
    z = corners_cam[:, 2]
    pts = [corners_cam[z >= near]]
    a, b = corners_cam[BOX_EDGES[:, 0]], corners_cam[BOX_EDGES[:, 1]]
    cross = (a[:, 2] - near) * (b[:, 2] - near) < 0
    if cross.any():
        t = (near - a[cross, 2]) / (b[cross, 2] - a[cross, 2])
        pts.append(a[cross] + t[:, None] * (b[cross] - a[cross]))
    return np.concatenate(pts)


def silhouette(corners_cam: np.ndarray, intrinsics: np.ndarray, near: float = MIN_DEPTH) -> np.ndarray:
    """(8, 3) box corners in the camera frame -> (H, 2) pixel polygon of the projected box (cut at ``near``)."""
    pts = front_vertices(corners_cam, near)
    if not len(pts):
        return np.zeros((0, 2))
    uvw = pts @ np.asarray(intrinsics, dtype=np.float64).T
    return convex_hull(uvw[:, :2] / uvw[:, 2:3])


def silhouette_cut(
    corners_cam: np.ndarray, intrinsics: np.ndarray, width: int, height: int, near: float = MIN_DEPTH
) -> tuple[np.ndarray, np.ndarray, float]:
    """(8, 3) box corners in the camera frame -> (silhouette (H, 2), its part inside the image (P, 2), truncation).

    The image is [0, W-1] x [0, H-1] (the centres of the border pixels, as KITTI clips). Truncation is the share of
    the silhouette's area outside the image, KITTI's "object leaving image boundaries": 0 inside, 1 outside or behind
    the near plane (no silhouette)."""
    hull = silhouette(corners_cam, intrinsics, near)
    inside = clip_polygon(hull, 0.0, 0.0, width - 1.0, height - 1.0)
    area = polygon_area(hull)
    truncation = float(np.clip(1.0 - polygon_area(inside) / area, 0.0, 1.0)) if area > 0 else 1.0
    return hull, inside, truncation


def _corners_cam(boxes: np.ndarray, box2cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 7) boxes, (4, 4) camera-optical-from-box-frame -> the boxes as (N, 7) float64 and their (N, 8, 3)
    corners in the camera frame."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    T = np.asarray(box2cam, dtype=np.float64)
    return boxes, corners_3d(boxes) @ T[:3, :3].T + T[:3, 3]


def box_truncation(boxes: np.ndarray, box2cam: np.ndarray, intrinsics: np.ndarray, width: int, height: int):
    """(N, 7) boxes, (4, 4) camera-optical-from-box-frame -> (N,) KITTI truncation in [0, 1] (``silhouette_cut``).

    The one definition of ``Truth.truncation`` (filled by the sensor rig) and of the KITTI labels' truncation."""
    boxes, corners = _corners_cam(boxes, box2cam)
    out = np.full(len(boxes), np.nan)
    # the two answers that need no polygon (~80 % of a frame's boxes): a solid box with every corner in front and
    # projected inside the image is not truncated (its silhouette is inside: 1 - area / area = 0), and one behind
    # the near plane or wholly beyond one image border is (no silhouette, or none of it inside: 1)
    z = corners[..., 2]
    front = (z >= MIN_DEPTH).all(axis=1)
    uvw = corners @ np.asarray(intrinsics, dtype=np.float64).T
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = uvw[..., 0] / uvw[..., 2], uvw[..., 1] / uvw[..., 2]
    solid = (boxes[:, 3:6] > 0).all(axis=1)
    within = ((u >= 0) & (u <= width - 1.0) & (v >= 0) & (v <= height - 1.0)).all(axis=1)
    beyond = (u < 0).all(axis=1) | (u > width - 1.0).all(axis=1) | (v < 0).all(axis=1) | (v > height - 1.0).all(axis=1)
    out[front & solid & within] = 0.0
    out[(z < MIN_DEPTH).all(axis=1) | (front & solid & beyond)] = 1.0
    for i in np.flatnonzero(np.isnan(out)):
        out[i] = silhouette_cut(corners[i], intrinsics, width, height)[2]
    return out


def box_truncation_reference(boxes: np.ndarray, box2cam: np.ndarray, intrinsics: np.ndarray, width: int, height: int):
    """``box_truncation`` with every box through ``silhouette_cut`` (the reference of its shortcuts)."""
    _, corners = _corners_cam(boxes, box2cam)
    return np.array([silhouette_cut(c, intrinsics, width, height)[2] for c in corners], dtype=np.float64)


# ---------------------------------------------------------------------------------------------------------------------
# labels


def kitti_calib(calib: CameraCalib) -> KittiCalib:
    """Our camera calibration as KITTI matrices (rectification identity, P2 = [K | 0])."""
    P2 = np.zeros((3, 4))
    P2[:, :3] = calib.intrinsics
    return KittiCalib(
        P2=P2, R0_rect=np.eye(3), Tr_velo_to_cam=np.asarray(calib.lidar2cam)[:3].copy(), Tr_imu_to_velo=np.eye(4)[:3]
    )


def calib_text(calib: CameraCalib) -> str:
    """The KITTI object calibration file of one camera."""
    k = kitti_calib(calib)

    def row(name: str, m: np.ndarray) -> str:
        return f"{name}: " + " ".join(f"{v:.12e}" for v in np.asarray(m).ravel())

    lines = [row(f"P{i}", k.P2) for i in range(4)]
    lines += [
        row("R0_rect", k.R0_rect),
        row("Tr_velo_to_cam", k.Tr_velo_to_cam),
        row("Tr_imu_to_velo", k.Tr_imu_to_velo),
    ]
    return "\n".join(lines) + "\n"


def _truth_column(truth: Truth, name: str, n: int, default) -> np.ndarray:
    values = np.asarray(getattr(truth, name))
    if len(values) == n:
        return values
    if len(values) == 0 and default is not None:
        return np.full(n, default)
    raise ValueError(f"Truth.{name}: has {len(values)} entries for {n} boxes")


def camera_objects(truth: Truth, calib: CameraCalib, config: KittiExportConfig | None = None) -> CameraObjects:
    """Select the truth objects in the camera's view and compute their KITTI fields (module doc)."""
    cfg = config or KittiExportConfig()
    n = len(truth)
    boxes = np.asarray(truth.boxes, dtype=np.float64).reshape(n, 7)
    num_points = _truth_column(truth, "num_points", n, None)
    cam = lidar_to_cam_boxes(boxes, kitti_calib(calib))  # (N, 7)
    lidar2cam = np.asarray(calib.lidar2cam, dtype=np.float64)
    _, corners = _corners_cam(boxes, lidar2cam)  # (N, 8, 3) camera frame
    centre_depth = boxes[:, :3] @ lidar2cam[2, :3] + lidar2cam[2, 3]
    x1, y1 = calib.width - 1.0, calib.height - 1.0
    known = np.asarray(truth.truncation, dtype=np.float64)  # the truth's own (the rig's), where it has them
    known = known if len(known) == n else np.full(n, np.nan)
    pixel_boxes = np.asarray(truth.bbox2d, dtype=np.float64).reshape(-1, 4)
    pixel_boxes = pixel_boxes if cfg.box2d is Box2D.VISIBLE and len(pixel_boxes) == n else None
    visible = np.asarray(truth.visible, dtype=np.float64)
    rows, bbox, trunc, unknown = [], [], [], 0
    for i in np.flatnonzero(centre_depth > MIN_DEPTH):
        _, inside, truncation = silhouette_cut(corners[i], calib.intrinsics, calib.width, calib.height)
        if polygon_area(inside) <= 0:
            continue
        if pixel_boxes is not None and np.isfinite(pixel_boxes[i]).all():
            box = np.clip(pixel_boxes[i], 0.0, [x1, y1, x1, y1])
        elif cfg.box2d is not Box2D.PROJECTED:
            box = np.r_[inside.min(axis=0), inside.max(axis=0)]
            unknown += pixel_boxes is not None and len(visible) == n and visible[i] > 0
        else:
            uvw = corners[i] @ np.asarray(calib.intrinsics, dtype=np.float64).T
            uv = uvw[:, :2] / np.maximum(uvw[:, 2:3], MIN_DEPTH)
            box = np.clip(np.r_[uv.min(axis=0), uv.max(axis=0)], 0.0, [x1, y1, x1, y1])
        rows.append(i)
        bbox.append(box)
        trunc.append(float(known[i]) if np.isfinite(known[i]) else truncation)
    idx = np.array(rows, dtype=np.int64)
    bbox2d, truncation = np.array(bbox, dtype=np.float64).reshape(-1, 4), np.array(trunc, dtype=np.float64)
    if unknown:
        warnings.warn(
            f"KITTI export: {unknown} visible object(s) have no pixel box (Truth.bbox2d unknown: data generated "
            "before the field); their 2-D boxes are the 3-D boxes' silhouettes (KittiExportConfig.box2d)",
            stacklevel=2,
        )
    labelled = (num_points[idx] >= cfg.min_points) & (np.hypot(boxes[idx, 0], boxes[idx, 1]) <= cfg.max_range)
    if cfg.unseen is Unseen.DROP:
        idx, labelled, bbox2d, truncation = idx[labelled], labelled[labelled], bbox2d[labelled], truncation[labelled]
    alpha = wrap_angle(cam[idx, 6] - np.arctan2(cam[idx, 0], cam[idx, 2]))
    return CameraObjects(idx, labelled, cam[idx], bbox2d, truncation, alpha)


def truncation_level(truncation: np.ndarray) -> np.ndarray:
    """Truncated fraction (N,) -> KITTI tracking truncation level 0, 1, 2."""
    return np.searchsorted(np.asarray(TRUNCATION_LEVELS), np.asarray(truncation), side="right").astype(np.int64)


def kitti_labels(truth: Truth, objs: CameraObjects, frame: int = 0, tracking: bool = False) -> KittiLabels:
    """The KITTI labels of one frame's ``objs`` (DontCare rows with the layout's placeholders); tracking labels have
    track ids and truncation levels."""
    m = len(objs.index)
    occlusion = _truth_column(truth, "occlusion", len(truth), UNKNOWN_OCCLUSION)[objs.index].astype(np.int64)
    labels = KittiLabels(
        frame=np.full(m, frame, dtype=np.int64),
        track_id=np.asarray(truth.track_ids, dtype=np.int64)[objs.index] if tracking else np.full(m, -1),
        type_name=np.array([CLASS_NAMES[int(c)] for c in np.asarray(truth.labels)[objs.index]], dtype="<U14"),
        truncation=truncation_level(objs.truncation).astype(np.float64) if tracking else objs.truncation.copy(),
        occlusion=occlusion,
        alpha=objs.alpha.copy(),
        bbox2d=objs.bbox2d.copy(),
        boxes_cam=objs.boxes_cam.copy(),
        score=np.full(m, math.nan),
    )
    dc = ~objs.labelled
    if dc.any():
        trunc, occ, alpha, *box = DONTCARE_TRACKING if tracking else DONTCARE_OBJECT
        h, w, length, x, y, z, ry = box
        labels.type_name[dc] = "DontCare"
        labels.track_id[dc] = -1
        labels.truncation[dc] = trunc
        labels.occlusion[dc] = occ
        labels.alpha[dc] = alpha
        labels.boxes_cam[dc] = (x, y, z, h, w, length, ry)
    return labels


def _exact(v) -> str:
    """The shortest decimal that reads back (``float``) to the same double."""
    return repr(float(v))


def label_lines(labels: KittiLabels, tracking: bool, truncation_levels: bool | None = None) -> list[str]:
    """KITTI label lines, floats exact, the score column only where finite. Tracking lines lead with frame and track
    id; ``truncation_levels`` (default: ``tracking``) writes truncation as an integer, as the tracking devkits parse
    the levels of the ground truth."""
    levels = tracking if truncation_levels is None else truncation_levels
    lines = []
    for i in range(len(labels)):
        x, y, z, h, w, length, ry = labels.boxes_cam[i]
        trunc = str(int(labels.truncation[i])) if levels else _exact(labels.truncation[i])
        cols = [str(labels.type_name[i]), trunc, str(int(labels.occlusion[i])), _exact(labels.alpha[i])]
        cols += [_exact(v) for v in (*labels.bbox2d[i], h, w, length, x, y, z, ry)]
        if tracking:
            cols = [str(int(labels.frame[i])), str(int(labels.track_id[i]))] + cols
        if math.isfinite(labels.score[i]):
            cols.append(_exact(labels.score[i]))
        lines.append(" ".join(cols))
    return lines


def object_label_text(labels: KittiLabels) -> str:
    """A KITTI object label file (``label_2``)."""
    lines = label_lines(labels, tracking=False)
    return "\n".join(lines) + ("\n" if lines else "")


def tracking_label_text(labels: KittiLabels) -> str:
    """A KITTI tracking label file (``label_02``): truncation as levels."""
    lines = label_lines(labels, tracking=True)
    return "\n".join(lines) + ("\n" if lines else "")


def velodyne_bytes(frame: Frame) -> bytes:
    return np.ascontiguousarray(np.asarray(frame.points)[:, :4], dtype="<f4").tobytes()


def _check_frame(frame: Frame, what: str) -> None:
    if not frame.cameras or not frame.images:
        raise ValueError(f"{what}: KITTI export needs a camera (calibration and image); the frame has none")


def export_object(
    items: Iterable[tuple[Frame, Truth]], out: Path | str, start: int = 0, config: KittiExportConfig | None = None
) -> list[str]:
    """Write (Frame, Truth) pairs in the KITTI object layout under ``out``; returns the frame ids written.

    Ids count from ``start``; ``mapping.txt`` lists ``id sequence frame_index`` for each.
    """
    out = Path(out)
    for d in ("velodyne", "image_2", "calib", "label_2", "ImageSets"):
        (out / d).mkdir(parents=True, exist_ok=True)
    ids, mapping = [], []
    for k, (frame, truth) in enumerate(items, start=start):
        fid = f"{k:06d}"
        _check_frame(frame, f"frame {fid} ({frame.sequence}:{frame.frame_index})")
        calib = frame.cameras[0]
        labels = kitti_labels(truth, camera_objects(truth, calib, config))
        atomic_write(out / "velodyne" / f"{fid}.bin", velodyne_bytes(frame))
        atomic_write(out / "image_2" / f"{fid}.png", encode_image(frame.images[0], "png"))
        atomic_write(out / "calib" / f"{fid}.txt", calib_text(calib).encode())
        atomic_write(out / "label_2" / f"{fid}.txt", object_label_text(labels).encode())
        ids.append(fid)
        mapping.append(f"{fid} {frame.sequence or '-'} {frame.frame_index}")
    atomic_write(out / "ImageSets" / "train.txt", ("\n".join(ids) + "\n").encode())
    atomic_write(out / "mapping.txt", ("\n".join(mapping) + "\n").encode())
    return ids


def concat_labels(parts: list[KittiLabels]) -> KittiLabels:
    """The labels of several frames as one ``KittiLabels``, in the given order."""
    names = ("frame", "track_id", "type_name", "truncation", "occlusion", "alpha", "bbox2d", "boxes_cam", "score")
    if not parts:
        raise ValueError("concat_labels: no labels to concatenate")
    return KittiLabels(*(np.concatenate([getattr(p, n) for p in parts]) for n in names))


def tracking_labels(truths: list[Truth], calib: CameraCalib, config: KittiExportConfig | None = None) -> KittiLabels:
    """KITTI tracking labels (all frames of a sequence) of the objects in the camera's view."""
    parts = [kitti_labels(t, camera_objects(t, calib, config), frame=f, tracking=True) for f, t in enumerate(truths)]
    if not parts:  # no frames: no labels
        return kitti_labels(Truth(), camera_objects(Truth(), calib, config), tracking=True)
    return concat_labels(parts)


def oxts_text(ego_poses: np.ndarray) -> str:
    """(F, 4, 4) world-from-LiDAR poses -> KITTI OXTS lines (IMU = LiDAR frame).

    Inverts the devkit's Mercator projection around ``OXTS_ORIGIN``: ``perception.data.kitti_format.lidar_poses`` of
    these lines gives the poses relative to the first one. Velocities and accelerations are written as 0.
    """
    poses = np.asarray(ego_poses, dtype=np.float64)
    lat0, lon0, alt0 = OXTS_ORIGIN
    scale = math.cos(math.radians(lat0))
    tx0 = scale * EARTH_RADIUS * math.radians(lon0)
    ty0 = scale * EARTH_RADIUS * math.log(math.tan(math.radians(90.0 + lat0) / 2.0))
    rel = np.linalg.inv(poses[0]) @ poses if len(poses) else poses
    lines = []
    for T in rel:
        tx, ty, tz = tx0 + T[0, 3], ty0 + T[1, 3], alt0 + T[2, 3]
        lon = math.degrees(tx / (scale * EARTH_RADIUS))
        lat = math.degrees(2.0 * math.atan(math.exp(ty / (scale * EARTH_RADIUS)))) - 90.0
        R = T[:3, :3]
        pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
        vals = (
            [lat, lon, tz, roll, pitch, yaw] + [0.0] * 19 + [4, 10, 4, 4, 6]
        )  # navstat numsats posmode velmode orimode
        lines.append(" ".join(repr(float(v)) if i < 25 else str(v) for i, v in enumerate(vals)))
    return "\n".join(lines) + ("\n" if lines else "")


def export_tracking(
    sequences: Iterable[Iterable[tuple[Frame, Truth]]],
    out: Path | str,
    start: int = 0,
    config: KittiExportConfig | None = None,
) -> list[str]:
    """Write each sequence of (Frame, Truth) pairs as one KITTI tracking sequence; returns the sequence ids."""
    out = Path(out)
    for d in ("velodyne", "image_02", "calib", "label_02", "oxts"):
        (out / d).mkdir(parents=True, exist_ok=True)
    ids = []
    for s, items in enumerate(sequences, start=start):
        sid = f"{s:04d}"
        (out / "velodyne" / sid).mkdir(exist_ok=True)
        (out / "image_02" / sid).mkdir(exist_ok=True)
        truths, poses, calib = [], [], None
        for f, (frame, truth) in enumerate(items):
            _check_frame(frame, f"sequence {sid} frame {f}")
            calib = calib or frame.cameras[0]
            atomic_write(out / "velodyne" / sid / f"{f:06d}.bin", velodyne_bytes(frame))
            atomic_write(out / "image_02" / sid / f"{f:06d}.png", encode_image(frame.images[0], "png"))
            truths.append(truth)
            poses.append(np.asarray(frame.ego_pose, dtype=np.float64))
        if calib is None:
            raise ValueError(f"sequence {sid}: no frames to export")
        atomic_write(out / "calib" / f"{sid}.txt", calib_text(calib).encode())
        atomic_write(
            out / "label_02" / f"{sid}.txt", tracking_label_text(tracking_labels(truths, calib, config)).encode()
        )
        atomic_write(out / "oxts" / f"{sid}.txt", oxts_text(np.stack(poses)).encode())
        ids.append(sid)
    return ids


def tracking_output_text(labels: KittiLabels) -> str:
    """KITTI tracking lines of ``labels`` (frame order as given), floats exact; the score column only where finite.

    ``frame track_id type truncation occlusion alpha x1 y1 x2 y2 h w l x y z ry [score]``.
    """
    lines = label_lines(labels, tracking=True, truncation_levels=False)
    return "\n".join(lines) + ("\n" if lines else "")


def write_tracking_output(path: Path | str, labels: KittiLabels) -> Path:
    """Write one sequence of tracker output (``tracking_output_text``) atomically; frames must not go back."""
    if len(labels) and np.any(np.diff(labels.frame) < 0):
        raise ValueError(f"{path}: tracker output must be in frame order (the KITTI readers require it)")
    path = Path(path)
    atomic_write(path, tracking_output_text(labels).encode())
    return path
