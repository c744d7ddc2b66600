"""Cost-to-go of the static map: shortest path length (m) to the goal on an 8-connected grid around inflated obstacles.

A local sampling planner alone stalls in front of a wall between it and the goal; measuring progress with this
navigation function (as grid-based local planners do with their goal-distance map) removes such local minima.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from simval.planner.obstacles import obstacle_distance
from simval.world.social_force import Obstacles

UNREACHABLE = 1e6  # m, cost-to-go of blocked or unreachable cells


@dataclass(frozen=True)
class CostToGo:
    origin: np.ndarray  # (2,) world xy of cell (0, 0) centre, m
    resolution: float  # m per cell
    cost: np.ndarray  # (H, W) m to the goal; UNREACHABLE where blocked
    direction: np.ndarray  # (H, W) rad, heading of steepest descent
    goal: np.ndarray  # (2,)
    fallback: CostToGo | None = None  # the map used outside this grid (a local window's global map)

    @classmethod
    def build(cls, obstacles: Obstacles, goal, bounds, resolution: float = 0.25, inflation: float = 0.6) -> CostToGo:
        """bounds (x_min, x_max, y_min, y_max) m; cells within ``inflation`` of an obstacle are blocked."""
        goal = np.asarray(goal, dtype=np.float64)
        x0, x1, y0, y1 = bounds
        xs = np.arange(x0, x1 + resolution / 2, resolution)
        ys = np.arange(y0, y1 + resolution / 2, resolution)
        H, W = len(ys), len(xs)
        gx, gy = np.meshgrid(xs, ys)  # (H, W)
        free = obstacle_distance(obstacles, np.stack([gx, gy], -1)) > inflation  # (H, W)
        gi = int(np.clip(np.round((goal[1] - y0) / resolution), 0, H - 1))
        gj = int(np.clip(np.round((goal[0] - x0) / resolution), 0, W - 1))
        free[gi, gj] = True  # the goal is always a node
        idx = np.arange(H * W).reshape(H, W)
        rows, cols, wts = grid_edges(free, resolution)
        graph = coo_matrix((wts, (rows, cols)), shape=(H * W, H * W)).tocsr()
        dist = dijkstra(graph, directed=False, indices=idx[gi, gj]).reshape(H, W)
        dist = np.where(np.isfinite(dist), dist, UNREACHABLE)
        direction = descent_direction(dist)
        return cls(np.array([x0, y0]), resolution, dist, direction, goal)

    def with_blockers(self, blockers: Obstacles, center, half_size: float = 6.0, inflation: float = 0.6) -> CostToGo:
        """The cost-to-go in a window of +-``half_size`` m around ``center`` with ``blockers`` (e.g. standing
        agents) as extra obstacles; outside the window it is this map. The window's border cells keep this map's
        cost (a virtual source joins them with that cost), so paths through the window bend around the blockers."""
        H, W = self.cost.shape
        r = self.resolution
        c = np.asarray(center, dtype=np.float64)
        j0, j1 = np.clip(np.round((c[0] + np.array([-half_size, half_size]) - self.origin[0]) / r), 0, W - 1).astype(
            int
        )
        i0, i1 = np.clip(np.round((c[1] + np.array([-half_size, half_size]) - self.origin[1]) / r), 0, H - 1).astype(
            int
        )
        base = self.cost[i0 : i1 + 1, j0 : j1 + 1]  # (h, w)
        h, w = base.shape
        if h < 3 or w < 3:
            return self
        gx = self.origin[0] + np.arange(j0, j1 + 1) * r
        gy = self.origin[1] + np.arange(i0, i1 + 1) * r
        pts = np.stack(np.meshgrid(gx, gy), -1)  # (h, w, 2)
        free = (base < UNREACHABLE) & (obstacle_distance(blockers, pts) > inflation)
        gi = int(round((self.goal[1] - self.origin[1]) / r)) - i0
        gj = int(round((self.goal[0] - self.origin[0]) / r)) - j0
        goal_inside = 0 <= gi < h and 0 <= gj < w
        border = np.zeros((h, w), bool)
        border[[0, -1], :] = border[:, [0, -1]] = True
        src = np.flatnonzero((border & free).ravel())
        src_cost = base.ravel()[src]
        if goal_inside:
            free[gi, gj] = True
            src = np.append(src, gi * w + gj)
            src_cost = np.append(src_cost, 0.0)
        rows, cols, wts = grid_edges(free, r)
        n = h * w
        rows = np.concatenate([rows, np.full(len(src), n)])
        cols = np.concatenate([cols, src])
        wts = np.concatenate([wts, np.maximum(src_cost, 1e-9)])
        graph = coo_matrix((wts, (rows, cols)), shape=(n + 1, n + 1)).tocsr()
        dist = dijkstra(graph, directed=False, indices=n)[:n].reshape(h, w)
        dist = np.where(np.isfinite(dist), dist, UNREACHABLE)
        dist = escape_field(dist, base < UNREACHABLE, r)
        return CostToGo(np.array([gx[0], gy[0]]), r, dist, descent_direction(dist), self.goal, fallback=self)

    def _cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        H, W = self.cost.shape
        u = (xy[..., 0] - self.origin[0]) / self.resolution
        v = (xy[..., 1] - self.origin[1]) / self.resolution
        inside = (u >= -0.5) & (u <= W - 0.5) & (v >= -0.5) & (v <= H - 0.5)
        j = np.clip(np.round(u).astype(np.int64), 0, W - 1)
        i = np.clip(np.round(v).astype(np.int64), 0, H - 1)
        return i, j, inside

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) world xy -> (...,) cost-to-go (m). Outside the grid: straight-line distance plus the edge's cost."""
        xy = np.asarray(xy, dtype=np.float64)
        i, j, inside = self._cells(xy)
        c = self.cost[i, j]
        if self.fallback is not None:
            return np.where(inside, c, self.fallback(xy))
        edge = np.stack([self.origin[0] + j * self.resolution, self.origin[1] + i * self.resolution], -1)
        return np.where(inside, c, c + np.linalg.norm(xy - edge, axis=-1))

    def heading(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) -> (...,) rad, direction of steepest descent of the cost-to-go."""
        xy = np.asarray(xy, dtype=np.float64)
        i, j, inside = self._cells(xy)
        if self.fallback is not None:
            return np.where(inside, self.direction[i, j], self.fallback.heading(xy))
        return self.direction[i, j]


def escape_field(dist: np.ndarray, open_cells: np.ndarray, resolution: float) -> np.ndarray:
    """``dist`` with its unreachable cells that are ``open_cells`` (blocked only by the margin kept from standing
    agents, not by the map) set to the cost of the nearest reachable cell plus the straight distance to it: a robot
    that finds itself inside that margin (an agent stopped beside it) still sees which way leads out and on, where
    every cell around it would otherwise cost the same ``UNREACHABLE``."""
    reach = dist < UNREACHABLE
    fill = open_cells & ~reach
    if not fill.any() or not reach.any():
        return dist
    d, (ii, jj) = distance_transform_edt(~reach, sampling=resolution, return_indices=True)
    out = dist.copy()
    out[fill] = dist[ii[fill], jj[fill]] + d[fill]
    return out


def standing_mask(tracks, standing_speed: float = 0.3) -> np.ndarray:
    """(M,) bool: the tracks (``perception.core.types.Tracks``) slower than ``standing_speed`` m/s."""
    if not len(tracks):
        return np.zeros(0, bool)
    return np.hypot(tracks.velocities[:, 0], tracks.velocities[:, 1]) < standing_speed


def standing_blockers(tracks, xy, standing_speed: float = 0.3, window: float = 6.0) -> Obstacles:
    """The tracked agents (``perception.core.types.Tracks``, world frame) slower than ``standing_speed`` m/s whose
    centre lies within ``window`` + 2 m of ``xy`` (per axis), as box obstacles [x, y, half_l, half_w, yaw]."""
    if not len(tracks):
        return Obstacles.empty()
    near = np.max(np.abs(tracks.boxes[:, :2] - np.asarray(xy)), axis=1) <= window + 2.0
    b = tracks.boxes[standing_mask(tracks, standing_speed) & near]
    return Obstacles(np.stack([b[:, 0], b[:, 1], b[:, 3] / 2, b[:, 4] / 2, b[:, 6]], axis=1), np.zeros((0, 3)))


def grid_edges(free: np.ndarray, resolution: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges (rows, cols, lengths in m) of the 8-connected grid between free cells of an (H, W) mask."""
    H, W = free.shape
    idx = np.arange(H * W).reshape(H, W)
    flat = free.ravel()
    rows, cols, wts = [], [], []
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = idx[max(0, -di) : H - max(0, di), max(0, -dj) : W - max(0, dj)]
        b = idx[max(0, di) : H + min(0, di) or None, max(0, dj) : W + min(0, dj) or None]
        ok = flat[a.ravel()] & flat[b.ravel()]
        rows.append(a.ravel()[ok])
        cols.append(b.ravel()[ok])
        wts.append(np.full(ok.sum(), resolution * np.hypot(di, dj)))
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(wts)


def descent_direction(cost: np.ndarray) -> np.ndarray:
    """(H, W) cost -> (H, W) heading (rad) towards the cheapest of the 8 neighbours (rows are +y, columns +x)."""
    H, W = cost.shape
    pad = np.pad(cost, 1, constant_values=np.inf)
    best = np.full((H, W), np.inf)
    direction = np.zeros((H, W))
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di == 0 and dj == 0:
                continue
            nb = pad[1 + di : 1 + di + H, 1 + dj : 1 + dj + W]
            better = nb < best
            best = np.where(better, nb, best)
            direction = np.where(better, np.arctan2(di, dj), direction)
    return direction
