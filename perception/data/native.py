"""Reader of the native sequence format (``docs/formats.md``): point clouds, images, calibration, poses and truth.

The layout of one sequence folder::

    seq_0000/
      meta.json             format name and version, sequence name, frame count, point fields, image format, scenario
      calib.json            per camera: name, width, height, intrinsics (3x3), lidar2cam (4x4), distortion (5)
      poses.json            per frame: index, timestamp (s), ego_pose (4x4 world-from-LiDAR), num_points,
                            camera_time_offsets (s, per camera; absent in older sequences: 0)
      truth.jsonl           one JSON object per frame: boxes, labels, track ids, visibility, truncation, ...
      lidar/000000.bin      float32 little-endian (N, 5) [x, y, z, intensity, t_offset]
      image_0/000000.png    8-bit RGB (PNG, or JPEG when the writer was asked for it)
      done.json             written last: hash of every file and of the decoded arrays (completion marker)

Everything here uses numpy, json and OpenCV only (no simval); the writer lives in ``simval.io.native``. Every reader
raises ``ValueError`` naming the file for corrupt, truncated or inconsistent content.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from perception.core.numbers import is_finite_number
from perception.core.types import POINT_FIELDS, CameraCalib, Frame, Truth

FORMAT_NAME = "simval-native"
FORMAT_VERSION = 1
POINT_DTYPE = np.dtype("<f4")  # little-endian float32
POINT_DIM = len(POINT_FIELDS)  # 5
META_FILE = "meta.json"
CALIB_FILE = "calib.json"
POSES_FILE = "poses.json"
TRUTH_FILE = "truth.jsonl"
DONE_FILE = "done.json"
LIDAR_DIR = "lidar"
IMAGE_EXTENSIONS = {"png": ".png", "jpeg": ".jpg"}

# Truth fields stored per frame: name -> (numpy dtype, trailing shape)
TRUTH_FIELDS: dict[str, tuple[type, tuple[int, ...]]] = {
    "boxes": (np.float64, (7,)),
    "labels": (np.int64, ()),
    "track_ids": (np.int64, ()),
    "boxes_world": (np.float64, (7,)),
    "velocities": (np.float64, (3,)),
    "num_points": (np.int64, ()),
    "visible": (np.float64, ()),
    "occlusion": (np.int64, ()),
}
# Truth fields added after the first sequences were written: a line without one reads as unknown (Truth's
# TRUTH_UNKNOWN: NaN, -1), never as a measured value. Unknown floats are written as null.
# name -> (dtype, trailing shape, (lowest, highest))
OPTIONAL_TRUTH_FIELDS: dict[str, tuple[type, tuple[int, ...], tuple[float, float]]] = {
    "truncation": (np.float64, (), (0.0, 1.0)),
    "lidar_visible": (np.float64, (), (0.0, 1.0)),
    "lidar_rays": (np.int64, (), (-1, np.inf)),
    "bbox2d": (np.float64, (4,), (0.0, np.inf)),
}
CAMERA_TIME_OFFSETS = "camera_time_offsets"  # poses.json, per frame: CameraCalib.time_offset of each camera (s)


def lidar_name(index: int) -> str:
    return f"{LIDAR_DIR}/{index:06d}.bin"


def image_dir(camera: int) -> str:
    return f"image_{camera}"


def image_name(camera: int, index: int, image_format: str) -> str:
    return f"{image_dir(camera)}/{index:06d}{IMAGE_EXTENSIONS[image_format]}"


def array_sha256(a: np.ndarray) -> str:
    """Hash of an array's dtype, shape and bytes (for decoded images and point clouds)."""
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# ---------------------------------------------------------------------------------------------------------------------
# single files


def read_json(path: Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing")
    try:
        data = json.loads(path.read_text())
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, UnicodeDecodeError, a 4300-digit integer, nesting
        raise ValueError(f"{path}: corrupt or truncated JSON ({type(exc).__name__}: {str(exc)[:200]})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def read_points(path: Path, num_points: int | None = None) -> np.ndarray:
    """(N, 5) float32 points of one ``.bin`` file; ``num_points`` (from poses.json) detects truncation."""
    path = Path(path)
    raw = path.read_bytes()
    row = POINT_DIM * POINT_DTYPE.itemsize
    if len(raw) % row:
        raise ValueError(f"{path}: {len(raw)} bytes is not a whole number of {POINT_DIM}-float32 points (truncated?)")
    pts = np.frombuffer(raw, dtype=POINT_DTYPE).reshape(-1, POINT_DIM).astype(np.float32)
    if num_points is not None and len(pts) != num_points:
        raise ValueError(f"{path}: holds {len(pts)} points, poses.json says {num_points} (truncated?)")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"{path}: point {int(np.argwhere(~np.isfinite(pts))[0, 0])} is not finite")
    return pts


# Messages libjpeg / libpng print while decoding data that is damaged but still decodes (a flipped byte in the
# entropy-coded data gives "Corrupt JPEG data: premature end of data segment" and a grey smear, no error).
_DECODE_WARNINGS = ("Corrupt JPEG", "Premature end", "libpng", "Invalid", "bad ", "JPEG datastream")


def decode_image(buf: np.ndarray) -> tuple[np.ndarray | None, str]:
    """``cv2.imdecode`` (BGR) and the decoder warning it printed, if any. OpenCV's codecs print warnings on file
    descriptor 2 and return an image anyway; they are captured here (in a temporary file, so a long message cannot
    block) and returned, so that a reader can treat them as errors. Other text on descriptor 2 is passed through."""
    import os
    import sys
    import tempfile

    import cv2

    sys.stderr.flush()
    with tempfile.TemporaryFile() as tmp:
        saved = os.dup(2)
        os.dup2(tmp.fileno(), 2)
        try:
            img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read().decode(errors="replace").strip()
    if text and not any(w in text for w in _DECODE_WARNINGS):
        print(text, file=sys.stderr)
        text = ""
    return img, text.splitlines()[0] if text else ""


def read_image(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB image of a PNG or JPEG file."""
    import cv2

    path = Path(path)
    buf = np.frombuffer(path.read_bytes(), dtype=np.uint8)
    img, warning = decode_image(buf) if len(buf) else (None, "")
    if warning:
        raise ValueError(f"{path}: corrupt image data ({warning})")
    if img is None:
        raise ValueError(f"{path}: not a decodable PNG/JPEG image (corrupt or truncated)")
    if path.suffix == ".png" and not buf[-12:].tobytes().endswith(b"IEND\xaeB`\x82"):
        raise ValueError(f"{path}: PNG without its end chunk (truncated)")
    if path.suffix == ".jpg" and buf[-2:].tobytes() != b"\xff\xd9":
        raise ValueError(f"{path}: JPEG without its end marker (truncated)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)  # a SIMD channel swap (a reversed-stride copy is ~10x slower)


def _matrix(value, shape: tuple[int, int], where: str) -> np.ndarray:
    try:
        m = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected a {shape[0]}x{shape[1]} matrix of numbers, got {value!r}") from None
    if m.shape != shape or not np.all(np.isfinite(m)):
        raise ValueError(f"{where}: expected a finite {shape[0]}x{shape[1]} matrix, got shape {m.shape}")
    return m


def _count(value, where: str) -> int:
    """A non-negative integer field (image width, height, point count); JSON floats like 640.0 are accepted."""
    if not is_finite_number(value) or value < 0 or value != int(value):
        raise ValueError(f"{where}: expected a non-negative integer, got {value!r}")
    return int(value)


def calib_from_json(d: dict, where: str) -> CameraCalib:
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(d).__name__}")
    try:
        width, height = _count(d["width"], f"{where}.width"), _count(d["height"], f"{where}.height")
        # sequences written before lens distortion existed hold pinhole images: a missing field is no distortion
        dist = _matrix([d.get("distortion", [0.0] * 5)], (1, 5), f"{where}.distortion")[0]
        return CameraCalib(
            intrinsics=_matrix(d["intrinsics"], (3, 3), f"{where}.intrinsics"),
            lidar2cam=_matrix(d["lidar2cam"], (4, 4), f"{where}.lidar2cam"),
            width=width,
            height=height,
            distortion=dist,
        )
    except KeyError as exc:
        raise ValueError(f"{where}: missing field {exc.args[0]!r}") from None


def calib_to_json(c: CameraCalib, name: str) -> dict:
    return {
        "name": name,
        "width": int(c.width),
        "height": int(c.height),
        "intrinsics": np.asarray(c.intrinsics, dtype=np.float64).tolist(),
        "lidar2cam": np.asarray(c.lidar2cam, dtype=np.float64).tolist(),
        "distortion": np.asarray(c.distortion, dtype=np.float64).reshape(5).tolist(),  # OpenCV k1 k2 p1 p2 k3
    }


def truth_to_json(frame: int, truth: Truth) -> dict:
    """One line of truth.jsonl (floats written with full precision: the round trip is exact)."""
    n = len(truth)
    out: dict = {"frame": int(frame), "timestamp": float(truth.timestamp)}
    for name, (dtype, trail) in TRUTH_FIELDS.items():
        a = np.asarray(getattr(truth, name), dtype=dtype)
        if a.shape != (n, *trail):
            raise ValueError(f"Truth.{name}: expected shape {(n, *trail)} for {n} objects, got {a.shape}")
        out[name] = a.tolist()
    for name, (dtype, trail, _) in OPTIONAL_TRUTH_FIELDS.items():
        a = np.asarray(getattr(truth, name), dtype=dtype)
        if a.size == 0:
            a = a.reshape((0, *trail))
        if a.shape != (n, *trail):
            raise ValueError(f"Truth.{name}: expected shape {(n, *trail)} for {n} objects, got {a.shape}")
        out[name] = np.where(np.isnan(a), None, a).tolist() if a.dtype.kind == "f" else a.tolist()  # NaN -> null
    offset = float(truth.camera_time_offset)
    if not np.isfinite(offset):
        raise ValueError(f"Truth.camera_time_offset: expected a finite number of seconds, got {offset!r}")
    out["camera_time_offset"] = offset
    return out


def truth_from_json(d: dict, ego_pose: np.ndarray, where: str) -> Truth:
    fields = {}
    n = None
    for name, (dtype, trail) in TRUTH_FIELDS.items():
        if name not in d:
            raise ValueError(f"{where}: missing field {name!r}")
        try:
            a = np.asarray(d[name], dtype=dtype)
        except (TypeError, ValueError, OverflowError):  # OverflowError: an integer beyond int64
            raise ValueError(f"{where}: field {name!r} is not an array of numbers") from None
        if a.size == 0:
            a = a.reshape((0, *trail))
        n = len(a) if n is None else n
        if a.shape != (n, *trail):
            raise ValueError(f"{where}: field {name!r} has shape {a.shape}, expected {(n, *trail)}")
        fields[name] = a
    n = 0 if n is None else n
    for name, (dtype, trail, (lo, hi)) in OPTIONAL_TRUTH_FIELDS.items():
        if name not in d:  # written before the field existed: Truth fills in "unknown"
            continue
        value = d[name]
        if not isinstance(value, list) or (dtype is np.int64 and None in value):
            raise ValueError(f"{where}: field {name!r} is not an array of numbers")
        try:
            a = np.asarray(value, dtype=dtype)  # null -> NaN (unknown)
        except (TypeError, ValueError, OverflowError):
            raise ValueError(f"{where}: field {name!r} is not an array of numbers") from None
        if a.size == 0:
            a = a.reshape((0, *trail))
        if a.shape != (n, *trail):
            raise ValueError(f"{where}: field {name!r} has shape {a.shape}, expected {(n, *trail)}")
        bad = ~np.isnan(a) & ((a < lo) | (a > hi)) if dtype is np.float64 else (a < lo) | (a > hi)
        if bad.any():
            k = int(np.flatnonzero(bad.reshape(n, -1).any(axis=1))[0])
            raise ValueError(f"{where}: field {name!r}[{k}] = {a[k].tolist()!r} lies outside [{lo}, {hi}]")
        fields[name] = a
    ts = d.get("timestamp", 0.0)
    if not is_finite_number(ts):
        raise ValueError(f"{where}: field 'timestamp' expected a finite number, got {ts!r}")
    offset = d.get("camera_time_offset", 0.0)  # before the field: every image was taken at the reference time
    if not is_finite_number(offset):
        raise ValueError(f"{where}: field 'camera_time_offset' expected a finite number, got {offset!r}")
    return Truth(**fields, ego_pose=ego_pose, timestamp=float(ts), camera_time_offset=float(offset))


# ---------------------------------------------------------------------------------------------------------------------
# a sequence


@dataclass(frozen=True)
class PoseEntry:
    index: int
    timestamp: float  # s
    ego_pose: np.ndarray  # (4, 4) world-from-LiDAR
    num_points: int
    camera_time_offsets: tuple[float, ...] = ()  # s, per camera, as stamped (missing in poses.json: all 0)


class NativeSequence:
    """One sequence folder. ``len(seq)`` frames; ``seq.frame(i)``, ``seq.truth(i)``, ``seq[i] -> (Frame, Truth)``.

    Metadata, calibration, poses and truth are read (and checked) when the sequence is opened; points and images
    when a frame is asked for.
    """

    def __init__(self, path: Path | str):
        self.path = Path(path)
        meta_path = self.path / META_FILE
        self.meta = read_json(meta_path)
        if self.meta.get("format") != FORMAT_NAME:
            raise ValueError(f"{meta_path}: format is {self.meta.get('format')!r}, expected {FORMAT_NAME!r}")
        if self.meta.get("version") != FORMAT_VERSION:
            raise ValueError(f"{meta_path}: version {self.meta.get('version')!r} is not supported ({FORMAT_VERSION})")
        fields = self.meta.get("point_fields")
        if not isinstance(fields, list) or tuple(fields) != POINT_FIELDS:
            raise ValueError(f"{meta_path}: point_fields {self.meta.get('point_fields')!r}, expected {POINT_FIELDS}")
        self.image_format = self.meta.get("image_format", "png")
        if not isinstance(self.image_format, str) or self.image_format not in IMAGE_EXTENSIONS:
            known = list(IMAGE_EXTENSIONS)
            raise ValueError(f"{meta_path}: image_format {self.image_format!r}, expected one of {known}")
        self.name = str(self.meta.get("name", self.path.name))
        calib_path = self.path / CALIB_FILE
        cams = read_json(calib_path).get("cameras")
        if not isinstance(cams, list):
            raise ValueError(f"{calib_path}: missing list 'cameras'")
        self.cameras = [calib_from_json(c, f"{calib_path}: cameras[{i}]") for i, c in enumerate(cams)]
        self.camera_names = [str(c.get("name", f"cam{i}")) for i, c in enumerate(cams)]
        self.poses = self._read_poses()
        self._truth = self._read_truth()

    def _read_poses(self) -> list[PoseEntry]:
        path = self.path / POSES_FILE
        frames = read_json(path).get("frames")
        if not isinstance(frames, list):
            raise ValueError(f"{path}: missing list 'frames'")
        n = self.meta.get("num_frames")
        if n != len(frames):
            raise ValueError(f"{path}: {len(frames)} frames, {META_FILE} says {n}")
        out = []
        for i, f in enumerate(frames):
            where = f"{path}: frames[{i}]"
            if not isinstance(f, dict):
                raise ValueError(f"{where}: expected a JSON object, got {type(f).__name__}")
            missing = [k for k in ("index", "timestamp", "ego_pose", "num_points") if k not in f]
            if missing:
                raise ValueError(f"{where}: missing field {missing[0]!r}")
            ts = f["timestamp"]
            if not is_finite_number(ts):
                raise ValueError(f"{where}.timestamp: expected a finite number, got {ts!r}")
            offsets = f.get(CAMERA_TIME_OFFSETS, [0.0] * len(self.cameras))  # older sequences: taken at the timestamp
            if (
                not isinstance(offsets, list)
                or len(offsets) != len(self.cameras)
                or not all(is_finite_number(v) for v in offsets)
            ):
                raise ValueError(
                    f"{where}.{CAMERA_TIME_OFFSETS}: expected {len(self.cameras)} finite numbers (s), got {offsets!r}"
                )
            entry = PoseEntry(
                _count(f["index"], f"{where}.index"),
                float(ts),
                _matrix(f["ego_pose"], (4, 4), f"{where}.ego_pose"),
                _count(f["num_points"], f"{where}.num_points"),
                tuple(float(v) for v in offsets),
            )
            if entry.index != i:
                raise ValueError(f"{where}: index {entry.index}, expected {i}")
            out.append(entry)
        return out

    def _read_truth(self) -> list[dict]:
        path = self.path / TRUTH_FILE
        if not path.is_file():
            raise FileNotFoundError(f"{path}: missing")
        rows = []
        try:
            text = path.read_text()
        except UnicodeDecodeError as exc:
            raise ValueError(f"{path}: not UTF-8 text ({exc})") from None
        for line_no, line in enumerate(text.splitlines(), start=1):
            try:
                d = json.loads(line)
            except (ValueError, RecursionError) as exc:  # JSONDecodeError, a 4300-digit integer, deep nesting
                raise ValueError(f"{path}:{line_no}: corrupt or truncated line ({str(exc)[:200]})") from None
            if not isinstance(d, dict) or d.get("frame") != line_no - 1:
                raise ValueError(f"{path}:{line_no}: expected the object of frame {line_no - 1}")
            rows.append(d)
        if len(rows) != len(self.poses):
            raise ValueError(f"{path}: {len(rows)} lines, expected one per frame ({len(self.poses)}) (truncated?)")
        return rows

    def __len__(self) -> int:
        return len(self.poses)

    def __getitem__(self, i: int) -> tuple[Frame, Truth]:
        return self.frame(i), self.truth(i)

    def _check_index(self, i: int) -> int:
        if not 0 <= i < len(self):
            raise IndexError(f"{self.path}: frame {i} out of range (0..{len(self) - 1})")
        return i

    def points(self, i: int) -> np.ndarray:
        p = self.poses[self._check_index(i)]
        return read_points(self.path / lidar_name(i), p.num_points)

    def images(self, i: int) -> list[np.ndarray]:
        self._check_index(i)
        out = []
        for c, calib in enumerate(self.cameras):
            path = self.path / image_name(c, i, self.image_format)
            img = read_image(path)
            if img.shape != (calib.height, calib.width, 3):
                raise ValueError(f"{path}: image is {img.shape}, calibration says {(calib.height, calib.width, 3)}")
            out.append(img)
        return out

    def frame(self, i: int, with_images: bool = True) -> Frame:
        p = self.poses[self._check_index(i)]
        cameras = [
            replace(c, time_offset=t) if t != 0.0 else c
            for c, t in zip(self.cameras, p.camera_time_offsets, strict=True)
        ]
        return Frame(
            points=self.points(i),
            images=self.images(i) if with_images else [],
            cameras=cameras,
            ego_pose=p.ego_pose.copy(),
            timestamp=p.timestamp,
            frame_index=i,
            sequence=self.name,
        )

    def truth(self, i: int) -> Truth:
        p = self.poses[self._check_index(i)]
        return truth_from_json(self._truth[i], p.ego_pose.copy(), f"{self.path / TRUTH_FILE}:{i + 1}")

    def truths(self) -> list[Truth]:
        return [self.truth(i) for i in range(len(self))]

    def verify(self) -> None:
        """Check every file against the hashes of ``done.json``. Raises ValueError naming the first bad file."""
        done = read_json(self.path / DONE_FILE)
        files = done.get("files", {})
        if not isinstance(files, dict):
            raise ValueError(f"{self.path / DONE_FILE}: 'files' is not an object of path -> hash")
        for rel, digest in files.items():
            path = self.path / rel
            if not path.is_file():
                raise ValueError(f"{path}: listed in {DONE_FILE} but missing")
            if file_sha256(path) != digest:
                raise ValueError(f"{path}: content differs from its hash in {DONE_FILE} (corrupt or modified)")


def list_sequences(root: Path | str) -> list[Path]:
    """Completed sequence folders (those with ``done.json``) under a dataset root, sorted by name."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such dataset folder")
    return sorted(p.parent for p in root.glob(f"*/{DONE_FILE}"))


def open_dataset(root: Path | str) -> list[NativeSequence]:
    """Every completed sequence of a dataset root (or a single sequence folder)."""
    root = Path(root)
    if (root / META_FILE).is_file():
        return [NativeSequence(root)]
    seqs = list_sequences(root)
    if not seqs:
        raise ValueError(f"{root}: no completed sequence (no */{DONE_FILE})")
    return [NativeSequence(p) for p in seqs]
