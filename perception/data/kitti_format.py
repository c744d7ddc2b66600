"""Readers for the KITTI text formats, and conversion of KITTI camera boxes to the project's box convention.

Used by the frame loader (``perception.data.kitti``), the scoring harness, the KITTI export and the tracking benchmark.

Formats (whitespace separated unless noted):

- object labels (``label_2/000123.txt``), one object per line, 15 columns, 16 with a detection score::

      type truncated occluded alpha x1 y1 x2 y2 h w l x y z ry [score]

- tracking labels / results (``label_02/0001.txt``), 17 columns, 18 with a score::

      frame track_id type truncated occluded alpha x1 y1 x2 y2 h w l x y z ry [score]

- PointRCNN detections as shipped with AB3DMOT (comma separated, 15 columns)::

      frame, type (1 Pedestrian, 2 Car, 3 Cyclist), x1, y1, x2, y2, score, h, w, l, x, y, z, ry, alpha

- calibration: object style (``P2: ...``, ``R0_rect: ...``, ``Tr_velo_to_cam: ...``), raw tracking style
  (``R_rect ...``, ``Tr_velo_cam ...`` without colons), or a bare line of 12 / 16 numbers (P2 only, as mmdetection3d's
  demo ships it);
- OXTS GPS/IMU (``oxts/0001.txt``), 30 numbers per frame.

KITTI 3D boxes live in the rectified camera frame (x right, y down, z forward): ``(x, y, z)`` is the *bottom* centre,
``(h, w, l)`` the size and ``ry`` the rotation about +y (heading ``(cos ry, 0, -sin ry)``). ``KittiLabels.boxes_cam``
keeps them as ``(N, 7) [x, y, z, h, w, l, ry]``. Two conversions to the project's ``[x, y, z, l, w, h, yaw]`` are given:

- ``cam_to_lidar_boxes`` / ``lidar_to_cam_boxes``: into the LiDAR frame with the calibration (centres through
  ``inv(R0_rect @ Tr_velo_to_cam)``, ``yaw = -ry - pi/2``, as the KITTI devkit and mmdetection3d do); exact round trip;
- ``cam_to_upright_boxes``: a rigid re-labelling of the camera axes (x right, y forward, z up) that needs no
  calibration and preserves every IoU exactly; the tracking evaluation uses it, as AB3DMOT computes IoU in camera
  coordinates.

Every reader raises ``ValueError`` naming the file, line and value for bad input (wrong column count, non-numbers, NaN
or non-positive sizes, a fractional value in an integer column such as occlusion ``1.5``, occlusion outside -1..3,
truncation outside -1 / [0, 2] (fractions, or the levels 0 / 1 / 2 of tracking ground truth), unknown class names,
frame ids that go backwards, duplicated track ids in a frame). ``write_tracking_labels`` writes every float exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.core.boxes import wrap_angle
from perception.core.classes import ObjectClass
from perception.core.types import CameraCalib

# Every object type KITTI uses, with the project class it maps to (None: not one of our three classes).
KITTI_TYPES: dict[str, ObjectClass | None] = {
    "Car": ObjectClass.CAR,
    "Pedestrian": ObjectClass.PEDESTRIAN,
    "Cyclist": ObjectClass.CYCLIST,
    "Van": None,
    "Truck": None,
    "Person_sitting": None,
    "Person": None,
    "Tram": None,
    "Misc": None,
    "DontCare": None,
}
_TYPES_LOWER = {k.lower(): k for k in KITTI_TYPES}
_POINTRCNN_TYPES = {1: "Pedestrian", 2: "Car", 3: "Cyclist"}


@dataclass
class KittiLabels:
    """Objects of one KITTI file (all frames of a tracking file, or one frame of an object file)."""

    frame: np.ndarray  # (N,) int; 0 for object-label files
    track_id: np.ndarray  # (N,) int; -1 where absent (object labels, DontCare)
    type_name: np.ndarray  # (N,) str, canonical KITTI spelling ('Car', 'DontCare', ...)
    truncation: np.ndarray  # (N,) float in [0, 1] (object labels) or {0, 1, 2} (tracking labels); -1 DontCare
    occlusion: np.ndarray  # (N,) int 0 visible, 1 partly, 2 largely occluded, 3 unknown; -1 DontCare
    alpha: np.ndarray  # (N,) observation angle, rad
    bbox2d: np.ndarray  # (N, 4) [x1, y1, x2, y2] image pixels
    boxes_cam: np.ndarray  # (N, 7) [x, y, z, h, w, l, ry] rectified camera frame, bottom centre; metres, rad
    score: np.ndarray  # (N,) detection score; nan for ground truth
    source: str = ""  # the file the objects came from

    def __len__(self) -> int:
        return len(self.frame)

    def select(self, mask: np.ndarray) -> KittiLabels:
        """The objects where ``mask`` (N,) is true (or at the given indices)."""
        return KittiLabels(
            self.frame[mask],
            self.track_id[mask],
            self.type_name[mask],
            self.truncation[mask],
            self.occlusion[mask],
            self.alpha[mask],
            self.bbox2d[mask],
            self.boxes_cam[mask],
            self.score[mask],
            self.source,
        )

    @property
    def labels(self) -> np.ndarray:
        """(N,) ObjectClass value, -1 for types outside the three classes (Van, DontCare, ...)."""
        return np.array([-1 if KITTI_TYPES[t] is None else int(KITTI_TYPES[t]) for t in self.type_name], dtype=np.int64)

    @property
    def is_dontcare(self) -> np.ndarray:
        return self.type_name == "DontCare"


@dataclass(frozen=True)
class KittiCalib:
    """Camera calibration of a KITTI sequence or frame."""

    P2: np.ndarray  # (3, 4) rectified camera 2 projection
    R0_rect: np.ndarray  # (3, 3) rectifying rotation
    Tr_velo_to_cam: np.ndarray  # (3, 4) LiDAR -> camera 0
    Tr_imu_to_velo: np.ndarray  # (3, 4) IMU -> LiDAR (identity where the file has none)

    @property
    def velo_to_rect(self) -> np.ndarray:
        """(4, 4) rectified-camera-from-LiDAR: ``R0_rect @ Tr_velo_to_cam``."""
        R = np.eye(4)
        R[:3, :3] = self.R0_rect
        return R @ _homogeneous(self.Tr_velo_to_cam)

    @property
    def lidar2img(self) -> np.ndarray:
        """(4, 4) image-from-LiDAR, ``[u*d, v*d, d, 1] = lidar2img @ [x, y, z, 1]``."""
        return _homogeneous(self.P2) @ self.velo_to_rect

    def camera(self, width: int, height: int) -> CameraCalib:
        """Camera 2 as a ``CameraCalib``: intrinsics K = P2[:, :3]; P2's baseline offset K^-1 P2[:, 3] is folded into
        ``lidar2cam``, so that ``K @ lidar2cam`` equals ``lidar2img``."""
        K = self.P2[:, :3]
        offset = np.eye(4)
        offset[:3, 3] = np.linalg.solve(K, self.P2[:, 3])
        return CameraCalib(intrinsics=K.copy(), lidar2cam=offset @ self.velo_to_rect, width=width, height=height)


def _homogeneous(m34: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :] = m34
    return out


# ---------------------------------------------------------------------------------------------------------------------
# label files


def _read_text(path: Path) -> str:
    """The text of a KITTI file; bytes that are not UTF-8 are a ValueError naming the file and the offset."""
    raw = Path(path).read_bytes()
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text file (byte {raw[exc.start]:#04x} at offset {exc.start})") from None


INT64_MAX = 2**63 - 1


def _parse_int(value: str, path: Path, line_no: int, column: str) -> int:
    """An integer column (written as an integer or as an integral float, ``1.0``, as some tools do) that fits int64;
    a fractional value (``1.5``) is an error, never truncated."""
    number = _parse_float(value, path, line_no, column)
    if not number.is_integer():
        raise ValueError(f"{path}:{line_no}: column {column!r} is not an integer: {value!r}")
    out = int(number)
    if abs(out) > INT64_MAX:
        raise ValueError(f"{path}:{line_no}: column {column!r} is out of range: {value!r}")
    return out


def _parse_float(value: str, path: Path, line_no: int, column: str) -> float:
    try:
        out = float(value)
    except ValueError:
        raise ValueError(f"{path}:{line_no}: column {column!r} is not a number: {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{path}:{line_no}: column {column!r} is not finite: {value!r}")
    return out


def _canonical_type(name: str, path: Path, line_no: int) -> str:
    try:
        return _TYPES_LOWER[name.lower()]
    except KeyError:
        raise ValueError(
            f"{path}:{line_no}: unknown object type {name!r}; expected one of {', '.join(KITTI_TYPES)}"
        ) from None


_OBJECT_COLUMNS = ("truncated", "occluded", "alpha", "x1", "y1", "x2", "y2", "h", "w", "l", "x", "y", "z", "ry")
OCCLUSION_LEVELS = (-1, 0, 1, 2, 3)  # -1 DontCare / not given (detections), 0 visible .. 2 largely occluded, 3 unknown


def _check_truncation(value: float, raw: str, path: Path, line_no: int, tracking: bool) -> None:
    """-1 (DontCare, or not given as detectors write it), a fraction in [0, 1], or one of the truncation levels 0, 1, 2
    of the tracking ground truth, which object files derived from tracking sequences carry as well (the KITTI devkit
    sample ``label_2/000006.txt`` holds ``Car 2 ...``): [0, 2] in every file."""
    del tracking  # the same range for both layouts
    hi = 2.0
    if value != -1.0 and not 0.0 <= value <= hi:
        raise ValueError(f"{path}:{line_no}: column 'truncated' must be -1 or in [0, {hi:g}], got {raw!r}")


def _read_rows(path: Path, tracking: bool) -> KittiLabels:
    path = Path(path)
    lead = 2 if tracking else 0  # frame, track_id
    expected = (lead + 15, lead + 16)
    frames, ids, types, nums, scores = [], [], [], [], []
    last_frame = -1
    seen: set[tuple[int, int]] = set()
    for line_no, raw in enumerate(_read_text(path).splitlines(), start=1):
        fields = raw.split()
        if not fields:
            continue
        if len(fields) not in expected:
            what = "tracking" if tracking else "object"
            raise ValueError(
                f"{path}:{line_no}: expected {expected[0]} or {expected[1]} columns for a KITTI {what} label, "
                f"got {len(fields)}"
            )
        if tracking:
            frame = _parse_int(fields[0], path, line_no, "frame")
            tid = _parse_int(fields[1], path, line_no, "track_id")
            if frame < 0:
                raise ValueError(f"{path}:{line_no}: negative frame id {frame}")
            if frame < last_frame:
                raise ValueError(
                    f"{path}:{line_no}: frame id {frame} after frame {last_frame} (frames must not go back)"
                )
            last_frame = frame
        else:
            frame, tid = 0, -1
        name = _canonical_type(fields[lead], path, line_no)
        cols = zip(fields[lead + 1 : lead + 15], _OBJECT_COLUMNS, strict=True)
        values = [_parse_float(v, path, line_no, c) for v, c in cols]
        _check_truncation(values[0], fields[lead + 1], path, line_no, tracking)
        values[1] = occlusion = _parse_int(fields[lead + 2], path, line_no, "occluded")
        if occlusion not in OCCLUSION_LEVELS:
            raise ValueError(
                f"{path}:{line_no}: column 'occluded' must be one of {', '.join(map(str, OCCLUSION_LEVELS))}, "
                f"got {fields[lead + 2]!r}"
            )
        if name != "DontCare":
            h, w, length = values[7:10]
            if h <= 0 or w <= 0 or length <= 0:
                raise ValueError(f"{path}:{line_no}: non-positive box size (h, w, l) = ({h}, {w}, {length})")
            if tracking and tid >= 0:
                if (frame, tid) in seen:
                    raise ValueError(f"{path}:{line_no}: track id {tid} appears twice in frame {frame}")
                seen.add((frame, tid))
        score = _parse_float(fields[lead + 15], path, line_no, "score") if len(fields) == expected[1] else math.nan
        frames.append(frame)
        ids.append(tid)
        types.append(name)
        nums.append(values)
        scores.append(score)
    v = np.asarray(nums, dtype=np.float64).reshape(-1, 14)
    return KittiLabels(
        frame=np.asarray(frames, dtype=np.int64),
        track_id=np.asarray(ids, dtype=np.int64),
        type_name=np.asarray(types, dtype=object).astype(str) if types else np.zeros(0, dtype="<U14"),
        truncation=v[:, 0].copy(),
        occlusion=v[:, 1].astype(np.int64),
        alpha=v[:, 2].copy(),
        bbox2d=v[:, 3:7].copy(),
        boxes_cam=v[:, [10, 11, 12, 7, 8, 9, 13]].copy(),
        score=np.asarray(scores, dtype=np.float64),
        source=str(path),
    )


def read_object_labels(path: Path | str) -> KittiLabels:
    """One KITTI object label file (``label_2``; 15 columns, or 16 with detection scores)."""
    return _read_rows(Path(path), tracking=False)


def read_tracking_labels(path: Path | str) -> KittiLabels:
    """One KITTI tracking file (``label_02`` ground truth, 17 columns, or tracker output with a score, 18)."""
    return _read_rows(Path(path), tracking=True)


def read_pointrcnn_detections(path: Path | str) -> KittiLabels:
    """One sequence of the PointRCNN detections distributed with AB3DMOT (CSV, 15 columns)."""
    path = Path(path)
    rows, frames, types = [], [], []
    names = ("frame", "type", "x1", "y1", "x2", "y2", "score", "h", "w", "l", "x", "y", "z", "ry", "alpha")
    for line_no, raw in enumerate(_read_text(path).splitlines(), start=1):
        if not raw.strip():
            continue
        fields = raw.split(",")
        if len(fields) != 15:
            raise ValueError(f"{path}:{line_no}: expected 15 comma-separated columns, got {len(fields)}")
        vals = [_parse_float(f, path, line_no, c) for f, c in zip(fields, names, strict=True)]
        code = _parse_int(fields[1], path, line_no, "type")
        if code not in _POINTRCNN_TYPES:
            raise ValueError(f"{path}:{line_no}: unknown type code {code}; expected 1 (Ped), 2 (Car) or 3 (Cyc)")
        if min(vals[7:10]) <= 0:
            raise ValueError(f"{path}:{line_no}: non-positive box size (h, w, l) = {tuple(vals[7:10])}")
        frames.append(_parse_int(fields[0], path, line_no, "frame"))
        types.append(_POINTRCNN_TYPES[code])
        rows.append(vals)
    v = np.asarray(rows, dtype=np.float64).reshape(-1, 15)
    n = len(v)
    return KittiLabels(
        frame=np.asarray(frames, dtype=np.int64),
        track_id=np.full(n, -1, dtype=np.int64),
        type_name=np.asarray(types, dtype="<U14"),
        truncation=np.zeros(n),
        occlusion=np.zeros(n, dtype=np.int64),
        alpha=v[:, 14].copy(),
        bbox2d=v[:, 2:6].copy(),
        boxes_cam=v[:, [10, 11, 12, 7, 8, 9, 13]].copy(),
        score=v[:, 6].copy(),
        source=str(path),
    )


def _exact(value: float) -> str:
    """The shortest decimal that reads back (``float``) to the same double: integral values as integers (``0``,
    ``-1000``: what the KITTI devkits parse as integer columns), others by ``repr``."""
    value = float(value)
    if value.is_integer() and abs(value) < 2**53:
        return str(int(value))
    return repr(value)


def write_tracking_labels(path: Path | str, labels: KittiLabels) -> None:
    """Write objects in the KITTI tracking format (18 columns when scores are present).

    Every float is written exactly (``_exact``), so the file reads back to the same doubles: evaluations that
    threshold at the scores themselves (AB3DMOT's sAMOTA) re-score the file to the in-memory figures; six decimals
    would merge scores that differ beyond them.
    """
    lines = []
    for i in range(len(labels)):
        x, y, z, h, w, length, ry = labels.boxes_cam[i]
        cols = [
            f"{labels.frame[i]}",
            f"{labels.track_id[i]}",
            labels.type_name[i],
            _exact(labels.truncation[i]),
            f"{labels.occlusion[i]}",
            _exact(labels.alpha[i]),
            *(_exact(v) for v in labels.bbox2d[i]),
            *(_exact(v) for v in (h, w, length, x, y, z, ry)),
        ]
        if not math.isnan(labels.score[i]):
            cols.append(_exact(labels.score[i]))
        lines.append(" ".join(cols))
    Path(path).write_text("\n".join(lines) + ("\n" if lines else ""))


def read_seqmap(path: Path | str) -> list[tuple[str, int]]:
    """A KITTI tracking sequence map (``0001 empty 000000 000447`` per line) -> [(sequence name, number of frames)]."""
    path = Path(path)
    out = []
    for line_no, raw in enumerate(_read_text(path).splitlines(), start=1):
        fields = raw.split()
        if not fields:
            continue
        if len(fields) != 4:
            raise ValueError(f"{path}:{line_no}: expected 4 columns (sequence, empty, first, last), got {len(fields)}")
        try:
            name, first, last = f"{int(fields[0]):04d}", int(fields[2]), int(fields[3])
        except ValueError:
            raise ValueError(f"{path}:{line_no}: sequence and frame numbers must be integers: {raw!r}") from None
        out.append((name, last - first + 1))
    return out


# ---------------------------------------------------------------------------------------------------------------------
# calibration and poses

_CALIB_KEYS = {
    "P2": "P2",
    "R0_rect": "R0_rect",
    "R_rect": "R0_rect",
    "Tr_velo_to_cam": "Tr_velo_to_cam",
    "Tr_velo_cam": "Tr_velo_to_cam",
    "Tr_imu_to_velo": "Tr_imu_to_velo",
    "Tr_imu_velo": "Tr_imu_to_velo",
}
_CALIB_SIZES = {"P2": 12, "R0_rect": 9, "Tr_velo_to_cam": 12, "Tr_imu_to_velo": 12}


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def read_calib(path: Path | str) -> KittiCalib:
    """A KITTI calibration file in any of the three layouts described in the module docstring."""
    path = Path(path)
    lines = [ln for ln in _read_text(path).splitlines() if ln.strip()]
    found: dict[str, np.ndarray] = {}
    if len(lines) == 1 and _is_number(lines[0].split()[0]):
        nums = [_parse_float(v, path, 1, "P2") for v in lines[0].split()]
        if len(nums) not in (12, 16):
            raise ValueError(f"{path}:1: a bare calibration line needs 12 or 16 numbers (P2), got {len(nums)}")
        found["P2"] = np.asarray(nums[:12]).reshape(3, 4)
    else:
        for line_no, line in enumerate(lines, start=1):
            key, *vals = line.split()
            key = key.rstrip(":")
            if key not in _CALIB_KEYS:
                continue  # P0, P1, P3, S_xx, K_xx, ... are not needed
            name = _CALIB_KEYS[key]
            nums = [_parse_float(v, path, line_no, key) for v in vals]
            if len(nums) != _CALIB_SIZES[name]:
                raise ValueError(f"{path}:{line_no}: {key} needs {_CALIB_SIZES[name]} numbers, got {len(nums)}")
            found[name] = np.asarray(nums)
    if "P2" not in found:
        raise ValueError(f"{path}: no P2 entry")
    return KittiCalib(
        P2=found["P2"].reshape(3, 4),
        R0_rect=found.get("R0_rect", np.eye(3).ravel()).reshape(3, 3),
        Tr_velo_to_cam=found.get("Tr_velo_to_cam", np.eye(4)[:3].ravel()).reshape(3, 4),
        Tr_imu_to_velo=found.get("Tr_imu_to_velo", np.eye(4)[:3].ravel()).reshape(3, 4),
    )


def read_oxts(path: Path | str) -> np.ndarray:
    """(F, 30) OXTS packets of a sequence: lat, lon, alt, roll, pitch, yaw, ... (KITTI raw data format)."""
    path = Path(path)
    rows = []
    for line_no, raw in enumerate(_read_text(path).splitlines(), start=1):
        if not raw.strip():
            continue
        vals = raw.split()
        if len(vals) != 30:
            raise ValueError(f"{path}:{line_no}: expected 30 OXTS values, got {len(vals)}")
        rows.append([_parse_float(v, path, line_no, f"oxts[{i}]") for i, v in enumerate(vals)])
    return np.asarray(rows, dtype=np.float64).reshape(-1, 30)


EARTH_RADIUS = 6378137.0  # m, as in the KITTI devkit


def oxts_poses(oxts: np.ndarray) -> np.ndarray:
    """(F, 30) OXTS -> (F, 4, 4) world-from-IMU poses; the world frame is the first frame's IMU pose (z up).

    Mercator projection with the scale of the first latitude, and R = Rz(yaw) Ry(pitch) Rx(roll), as in the KITTI
    devkit (``convertOxtsToPose``).
    """
    oxts = np.asarray(oxts, dtype=np.float64)
    lat, lon, alt, roll, pitch, yaw = (oxts[:, i] for i in range(6))
    scale = np.cos(lat[0] * np.pi / 180.0)
    tx = scale * EARTH_RADIUS * lon * np.pi / 180.0
    ty = scale * EARTH_RADIUS * np.log(np.tan((90.0 + lat) * np.pi / 360.0))
    poses = np.zeros((len(oxts), 4, 4))
    for i in range(len(oxts)):
        cr, sr, cp, sp, cy, sy = (
            np.cos(roll[i]),
            np.sin(roll[i]),
            np.cos(pitch[i]),
            np.sin(pitch[i]),
            np.cos(yaw[i]),
            np.sin(yaw[i]),
        )
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        poses[i, :3, :3] = rz @ ry @ rx
        poses[i, :3, 3] = [tx[i], ty[i], alt[i]]
        poses[i, 3, 3] = 1.0
    if len(poses):
        poses = np.linalg.inv(poses[0]) @ poses
    return poses


def lidar_poses(oxts: np.ndarray, calib: KittiCalib) -> np.ndarray:
    """(F, 4, 4) world-from-LiDAR poses: ``world_from_imu @ inv(Tr_imu_to_velo)``; world = first IMU pose."""
    return oxts_poses(oxts) @ np.linalg.inv(_homogeneous(calib.Tr_imu_to_velo))


# ---------------------------------------------------------------------------------------------------------------------
# box conversions


def _check_cam_boxes(boxes_cam: np.ndarray) -> np.ndarray:
    b = np.asarray(boxes_cam, dtype=np.float64)
    if b.ndim != 2 or b.shape[1] != 7:
        raise ValueError(f"boxes_cam: expected shape (N, 7) [x, y, z, h, w, l, ry], got {b.shape}")
    if not np.all(np.isfinite(b)):
        raise ValueError(f"boxes_cam: row {int(np.argwhere(~np.isfinite(b))[0, 0])} is not finite")
    return b


def cam_to_upright_boxes(boxes_cam: np.ndarray) -> np.ndarray:
    """(N, 7) KITTI camera boxes -> (N, 7) ``[x, y, z, l, w, h, yaw]`` in the axes (x_cam, z_cam, -y_cam).

    A proper rotation of the camera frame (x right, y forward, z up), so overlaps are exactly those of the camera
    boxes; z becomes the box centre and yaw = -ry.
    """
    b = _check_cam_boxes(boxes_cam)
    x, y, z, h, w, length, ry = b.T
    return np.stack([x, z, -(y - h / 2.0), length, w, h, wrap_angle(-ry)], axis=1)


def cam_to_lidar_boxes(boxes_cam: np.ndarray, calib: KittiCalib) -> np.ndarray:
    """(N, 7) KITTI camera boxes -> (N, 7) LiDAR-frame boxes ``[x, y, z, l, w, h, yaw]`` (z at the box centre)."""
    b = _check_cam_boxes(boxes_cam)
    rect_to_velo = np.linalg.inv(calib.velo_to_rect)
    bottom = np.c_[b[:, :3], np.ones(len(b))] @ rect_to_velo.T  # (N, 4)
    h, w, length, ry = b[:, 3], b[:, 4], b[:, 5], b[:, 6]
    return np.stack([bottom[:, 0], bottom[:, 1], bottom[:, 2] + h / 2.0, length, w, h, wrap_angle(-ry - np.pi / 2)], 1)


def lidar_to_cam_boxes(boxes: np.ndarray, calib: KittiCalib) -> np.ndarray:
    """Inverse of ``cam_to_lidar_boxes``: (N, 7) LiDAR boxes -> (N, 7) ``[x, y, z, h, w, l, ry]`` camera boxes."""
    b = np.asarray(boxes, dtype=np.float64)
    if b.ndim != 2 or b.shape[1] != 7:
        raise ValueError(f"boxes: expected shape (N, 7) [x, y, z, l, w, h, yaw], got {b.shape}")
    bottom = np.c_[b[:, 0], b[:, 1], b[:, 2] - b[:, 5] / 2.0, np.ones(len(b))] @ calib.velo_to_rect.T
    return np.stack(
        [bottom[:, 0], bottom[:, 1], bottom[:, 2], b[:, 5], b[:, 4], b[:, 3], wrap_angle(-b[:, 6] - np.pi / 2)], 1
    )
