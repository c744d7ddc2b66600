"""Clearance between the robot's footprint and the agents' boxes, as the report's ``nav.min_separation``.

Rectangles are ``[x, y, half_x, half_y, yaw]`` (m, rad) in the world plane. The signed clearance of two rectangles
is their distance when they are apart and minus their penetration depth when they overlap (the shortest
translation that separates them, by the separating-axis test), so it is continuous through contact.

The robot's rectangle is its 1.1 x 0.65 m footprint (``WheelchairConfig``), the agents' are their ground-truth boxes;
both enclose every geom of the body, so the clearance of the geometry itself is at least this. A negative value with
no collision therefore means the boxes overlapped where the shapes inside them did not touch (a box corner over a
caster's gap, a walker's stride box over the robot's footrest), and the report says so.

``signed_clearance_reference`` samples both outlines densely, for the tests.
"""

from __future__ import annotations

import numpy as np


def _axes(rects: np.ndarray) -> np.ndarray:
    """(..., 5) -> (..., 2, 2) unit axes (rows: the rectangle's x and y axes)."""
    c, s = np.cos(rects[..., 4]), np.sin(rects[..., 4])
    return np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)


def corners(rects: np.ndarray) -> np.ndarray:
    """(..., 5) -> (..., 4, 2) corners, counter-clockwise."""
    signs = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])  # (4, 2)
    half = rects[..., None, 2:4] * signs  # (..., 4, 2)
    return rects[..., None, :2] + half @ _axes(rects)


def _point_distance(points: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """(..., P, 2) points, (..., 5) rectangles -> (..., P) distance of each point to its rectangle (0 inside)."""
    local = (points - rects[..., None, :2]) @ np.swapaxes(_axes(rects), -1, -2)  # (..., P, 2) in the rect's frame
    outside = np.maximum(np.abs(local) - rects[..., None, 2:4], 0.0)
    return np.hypot(outside[..., 0], outside[..., 1])


def _projected_half(rects: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Half extent of each rectangle along ``axis`` (..., 2)."""
    a = _axes(rects)  # (..., 2, 2)
    along = np.abs(np.einsum("...ij,...j->...i", a, axis))  # (..., 2)
    return rects[..., 2] * along[..., 0] + rects[..., 3] * along[..., 1]


def signed_clearance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rectangles a, b (..., 5), broadcast -> (...) m: distance when apart, minus the penetration depth on overlap."""
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    centre = b[..., :2] - a[..., :2]
    overlaps = []
    for axes in (_axes(a), _axes(b)):
        for k in range(2):
            u = axes[..., k, :]
            gap = np.abs(np.sum(centre * u, -1)) - _projected_half(a, u) - _projected_half(b, u)
            overlaps.append(-gap)  # > 0: the projections overlap by this much
    depth = np.min(np.stack(overlaps, -1), -1)  # > 0 on every axis: the rectangles intersect
    apart = np.minimum(_point_distance(corners(a), b).min(-1), _point_distance(corners(b), a).min(-1))
    return np.where(depth > 0, -depth, apart)


def signed_clearance_reference(a: np.ndarray, b: np.ndarray, samples: int = 200, directions: int = 180) -> float:
    """The same for one pair, by brute force on densely sampled outlines: their smallest distance when no sampled
    point of one lies inside the other, else minus the smallest shift of ``b`` (over ``directions``, by bisection)
    after which none does."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    t = np.linspace(0.0, 1.0, samples, endpoint=False)[:, None]

    def outline(r: np.ndarray) -> np.ndarray:
        c = corners(r)  # (..., 4, 2)
        return np.concatenate(
            [c[..., i, None, :] + t * (c[..., (i + 1) % 4, None, :] - c[..., i, None, :]) for i in range(4)], -2
        )

    def overlap(q: np.ndarray) -> np.ndarray:
        """(D, 5) shifted copies of b -> (D,) whether a sampled outline point of one lies inside the other."""
        a_in_q = (_point_distance(np.broadcast_to(outline(a), (len(q), 4 * samples, 2)), q) == 0).any(-1)
        q_in_a = (_point_distance(outline(q), np.broadcast_to(a, q.shape)) == 0).any(-1)
        return a_in_q | q_in_a

    if not overlap(b[None])[0]:
        return float(np.min(np.linalg.norm(outline(a)[:, None] - outline(b)[None], axis=-1)))
    angles = np.linspace(0.0, 2 * np.pi, directions, endpoint=False)
    u = np.stack([np.cos(angles), np.sin(angles)], -1)  # (D, 2)
    lo = np.zeros(directions)
    hi = np.full(directions, 2.0 * float(np.sum(a[2:4]) + np.sum(b[2:4])))  # shifted this far they are apart
    for _ in range(30):
        mid = (lo + hi) / 2
        moved = np.repeat(b[None], directions, 0)
        moved[:, :2] += mid[:, None] * u
        hit = overlap(moved)
        lo, hi = np.where(hit, mid, lo), np.where(hit, hi, mid)
    return -float(hi.min())


def footprint_clearances(
    robot_history: np.ndarray, footprint: tuple[float, float], agent_histories: list[np.ndarray], sizes: np.ndarray
) -> np.ndarray:
    """(F, A) signed clearance at every sensor frame between the robot's footprint and each agent's box.

    robot_history (F, 4) and each agent history (F, 4): [t, x, y, yaw] of the base / box centre; footprint
    (length, width) m; sizes (A, >=2) box [l, w, ...] m. NaN where an agent's pose is NaN."""
    robot = np.asarray(robot_history, np.float64)
    F = len(robot)
    if not agent_histories:
        return np.zeros((F, 0))
    half = np.broadcast_to(np.array(footprint, np.float64) / 2, (F, 2))
    robot_rects = np.concatenate([robot[:, 1:3], half, robot[:, 3:4]], axis=1)  # (F, 5)
    poses = np.stack([np.asarray(h, np.float64)[:F] for h in agent_histories], axis=1)  # (F, A, 4)
    halves = np.broadcast_to(np.asarray(sizes, np.float64)[None, :, :2] / 2, poses.shape[:2] + (2,))
    agent_rects = np.concatenate([poses[..., 1:3], halves, poses[..., 3:4]], axis=-1)  # (F, A, 5)
    return signed_clearance(robot_rects[:, None, :], agent_rects)
