"""Rerun recordings of a closed-loop run (``rr.save``: an offline ``.rrd`` file, no viewer, no network).

Entities (timelines ``frame`` and ``sim_time``):
- ``world/map``: the static obstacles (once);
- ``world/lidar``: the sweep in the world frame, coloured by intensity;
- ``world/truth``, ``world/detections``, ``world/tracks`` (labelled with their ids): boxes in the world frame;
- ``world/tracks/history``: each track's past positions; ``world/predictions``: its most likely modes;
- ``world/robot`` (footprint), ``world/robot/path`` and ``world/robot/plan`` (the chosen rollout);
- ``camera/image`` with ``camera/truth`` and ``camera/detections``: the 3D boxes projected into the image.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perception.core.boxes import corners_3d, transform_boxes
from perception.core.types import Frame
from simval.loop import FrameRecord
from simval.world import World

TRUTH, DETECTION, TRACK, PREDICTION = (40, 180, 80), (255, 150, 30), (40, 110, 230), (200, 60, 200)
BOX_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))


def _quats(yaw: np.ndarray) -> np.ndarray:
    """(N,) yaw -> (N, 4) xyzw quaternions about +z."""
    z = np.zeros_like(yaw)
    return np.stack([z, z, np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)


def project_boxes(
    boxes: np.ndarray, lidar2img: np.ndarray, width: int, height: int, min_depth: float = 0.3
) -> list[np.ndarray]:
    """(N, 7) boxes in the LiDAR frame -> one (12, 2, 2) array of pixel edges per box fully in front of the camera
    and overlapping the image."""
    out = []
    if not len(boxes):
        return out
    c = corners_3d(boxes)  # (N, 8, 3)
    h = np.concatenate([c, np.ones(c.shape[:2] + (1,))], axis=2) @ lidar2img.T  # (N, 8, 4)
    for pts in h:
        if (pts[:, 2] < min_depth).any():
            continue
        uv = pts[:, :2] / pts[:, 2:3]
        if uv[:, 0].max() < 0 or uv[:, 0].min() > width or uv[:, 1].max() < 0 or uv[:, 1].min() > height:
            continue
        out.append(uv[np.array(BOX_EDGES)])
    return out


class Recorder:
    """Logs each frame of a run to ``path``. Use as ``on_frame`` of ``ClosedLoop.run`` and ``close()`` at the end."""

    def __init__(
        self,
        path: Path,
        world: World,
        name: str = "simval",
        robot_size=(1.1, 0.65, 1.2),
        max_points: int = 8000,
        jpeg_quality: int = 85,
    ):
        """``max_points``: LiDAR points logged per frame (a seeded subset; 0 = all); ``jpeg_quality``: camera images
        are stored JPEG-compressed (0 = raw)."""
        import rerun as rr

        self.rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.stream = rr.RecordingStream(name, recording_id=f"{name}-{world.scenario.name}-{world.seed}")
        self.stream.save(str(self.path))
        self.robot_size = np.asarray(robot_size)
        self.max_points, self.jpeg_quality, self.seed = max_points, jpeg_quality, world.seed
        self.track_paths: dict[int, list[np.ndarray]] = {}
        self.robot_path: list[np.ndarray] = []
        ob = world.obstacles
        s = self.stream
        s.log(
            "world/map",
            rr.Boxes3D(
                centers=np.column_stack([ob.boxes[:, :2], np.full(len(ob.boxes), 1.0)]),
                half_sizes=np.column_stack([ob.boxes[:, 2:4], np.ones(len(ob.boxes))]),
                quaternions=_quats(ob.boxes[:, 4]),
                colors=(130, 130, 130),
            ),
            static=True,
        )
        if len(ob.circles):
            s.log(
                "world/map/round",
                rr.Cylinders3D(
                    lengths=np.full(len(ob.circles), 2.0),
                    radii=ob.circles[:, 2],
                    centers=np.column_stack([ob.circles[:, :2], np.ones(len(ob.circles))]),
                    colors=(130, 130, 130),
                ),
                static=True,
            )

    def _boxes(self, entity: str, boxes: np.ndarray, colour, labels=None) -> None:
        rr = self.rr
        self.stream.log(
            entity,
            rr.Boxes3D(
                centers=boxes[:, :3],
                half_sizes=boxes[:, 3:6] / 2,
                quaternions=_quats(boxes[:, 6]),
                colors=colour,
                labels=labels,
            ),
        )

    def __call__(self, rec: FrameRecord, frame: Frame) -> None:
        rr, s = self.rr, self.stream
        s.set_time("frame", sequence=rec.index)
        s.set_time("sim_time", duration=rec.time)
        ego = rec.truth.ego_pose
        if len(frame.points):
            p = frame.points
            if self.max_points and len(p) > self.max_points:
                keep = np.random.default_rng([self.seed, rec.index]).choice(len(p), self.max_points, replace=False)
                p = p[np.sort(keep)]
            world_xyz = p[:, :3] @ ego[:3, :3].T + ego[:3, 3]
            inten = np.clip(p[:, 3] / max(float(p[:, 3].max()), 1e-6), 0, 1)
            colours = (np.stack([inten, 0.4 + 0.6 * inten, 1.0 - 0.5 * inten], 1) * 255).astype(np.uint8)
            s.log("world/lidar", rr.Points3D(world_xyz, colors=colours, radii=0.02))
        t = rec.truth
        self._boxes("world/truth", t.boxes_world, TRUTH, [f"truth {int(i)}" for i in t.track_ids])
        det = rec.output.detections
        self._boxes("world/detections", transform_boxes(det.boxes, ego) if len(det) else np.zeros((0, 7)), DETECTION)
        tr, pr = rec.output.tracks, rec.output.predictions
        self._boxes("world/tracks", tr.boxes, TRACK, [f"id {int(i)}" for i in tr.track_ids])
        for tid, b in zip(tr.track_ids.tolist(), tr.boxes, strict=True):
            self.track_paths.setdefault(tid, []).append(np.array([b[0], b[1], 0.05]))
        live = set(tr.track_ids.tolist())
        s.log(
            "world/tracks/history",
            rr.LineStrips3D(
                [np.array(self.track_paths[i][-30:]) for i in live if len(self.track_paths[i]) > 1], colors=TRACK
            ),
        )
        strips, colours = [], []
        for m in range(len(pr)):
            for k in np.argsort(pr.scores[m])[::-1][:3]:
                strips.append(np.column_stack([pr.trajs[m, k], np.full(pr.trajs.shape[2], 0.1)]))
                colours.append((*PREDICTION, int(60 + 195 * pr.scores[m, k])))
        s.log("world/predictions", rr.LineStrips3D(strips, colors=colours))
        x, y, yaw = rec.robot[:3]
        self.robot_path.append(np.array([x, y, 0.05]))
        self._boxes("world/robot", np.array([[x, y, self.robot_size[2] / 2, *self.robot_size, yaw]]), (20, 20, 20))
        s.log("world/robot/path", rr.LineStrips3D([np.array(self.robot_path)], colors=(20, 20, 20)))
        roll = rec.plan.rollout
        s.log(
            "world/robot/plan",
            rr.LineStrips3D([np.column_stack([roll[:, :2], np.full(len(roll), 0.1)])], colors=(230, 30, 30)),
        )
        if frame.images:
            cam = frame.cameras[0]
            image = rr.Image(frame.images[0])
            s.log("camera/image", image.compress(jpeg_quality=self.jpeg_quality) if self.jpeg_quality else image)
            layers = (("camera/truth", t.boxes, TRUTH), ("camera/detections", det.boxes, DETECTION))
            for entity, boxes, colour in layers:
                edges = [e for box in project_boxes(boxes, cam.lidar2img, cam.width, cam.height) for e in box]
                s.log(entity, rr.LineStrips2D(edges, colors=colour))

    def close(self) -> None:
        self.stream.flush()
        self.stream.disconnect()
