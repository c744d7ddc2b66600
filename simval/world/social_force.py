"""Vectorised social-force model for walking pedestrians (the PySocialForce formulation).

Forces, summed and integrated semi-implicitly every behaviour step (``v <- cap(v + dt F)``):

- desired force ``(v0 e - v) / tau`` towards the current goal (``-v / tau`` once the goal is reached);
- social force of Moussaid et al. (2009) from every other agent (other walkers, standing pedestrians, cyclists, cars
  and the robot, which exert the force but are not moved by it);
- obstacle force ``exp(-(d - r) / sigma)`` away from the nearest point of every static obstacle within the threshold
  (obstacles are oriented boxes and circles, taken from the solid geoms of the map and parked cars);
- group forces of Moussaid et al. (2010): coherence towards the group's centre, repulsion between members closer
  than 0.55 m, and the gaze force that keeps the group's centre within the field of view.

Defaults are PySocialForce's. Two deliberate differences: the desired force uses each agent's preferred speed ``v0``
(PySocialForce uses the capped maximum ``1.3 v0``, which makes everyone walk at the cap), and the angle ``theta`` of
the social force is wrapped to (-pi, pi] (PySocialForce subtracts raw ``arctan2`` values, so pairs straddling the -x
axis get the wrong sign). Obstacles are exact boxes and circles instead of sampled line points.

Arrays: ``N`` walkers (moved), ``M`` other sources (not moved), ``K`` box and ``C`` circle obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class SocialForceConfig:
    radius: float = 0.35  # m, agent radius (obstacle distances are measured from it)
    tau: float = 0.5  # s, relaxation time of the desired force
    max_speed_factor: float = 1.3  # speeds are capped at this times the preferred speed
    goal_threshold: float = 0.3  # m, a goal closer than this is reached
    # social force (Moussaid 2009)
    social_factor: float = 5.1
    lambda_importance: float = 2.0
    gamma: float = 0.35
    n: float = 2.0
    n_prime: float = 3.0
    # static obstacles
    obstacle_factor: float = 10.0
    obstacle_sigma: float = 0.2  # m
    obstacle_threshold: float = 3.0  # m beyond the agent radius
    # groups (Moussaid 2010)
    group_coherence: float = 3.0
    group_repulsion: float = 1.0
    group_repulsion_threshold: float = 0.55  # m
    group_gaze: float = 4.0
    group_gaze_fov: float = 90.0  # deg, half-angle beyond which the head turn costs a force
    interaction_range: float = 10.0  # m, walker pairs farther apart exert no social force (see social_force)


def _box_nearest(px, py, box) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance from points to oriented boxes and the unit direction box -> point (elementwise, broadcasting).
    ``box[..., :]`` = [cx, cy, half_x, half_y, yaw]. A point inside gets distance 0 and the direction out of the
    nearest face."""
    cx, cy, hx, hy, yaw = (box[..., k] for k in range(5))
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = px - cx, py - cy
    lx, ly = dx * c + dy * s, -dx * s + dy * c  # in the box frame
    rx, ry = lx - np.clip(lx, -hx, hx), ly - np.clip(ly, -hy, hy)
    dist = np.sqrt(rx * rx + ry * ry)
    inside = dist == 0
    x_face = np.abs(lx) - hx > np.abs(ly) - hy  # the nearer face when inside
    rx = np.where(inside, np.where(x_face, np.where(lx >= 0, 1.0, -1.0), 0.0), rx)
    ry = np.where(inside, np.where(x_face, 0.0, np.where(ly >= 0, 1.0, -1.0)), ry)
    norm = np.maximum(np.sqrt(rx * rx + ry * ry), 1e-12)
    ux, uy = rx / norm, ry / norm
    return dist, ux * c - uy * s, ux * s + uy * c  # direction back in the world frame


def _circle_nearest(px, py, circle) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance from points to circles ``[cx, cy, r]`` (0 inside) and the unit direction centre -> point."""
    dx, dy = px - circle[..., 0], py - circle[..., 1]
    centre = np.maximum(np.sqrt(dx * dx + dy * dy), 1e-12)
    return np.maximum(centre - circle[..., 2], 0.0), dx / centre, dy / centre


@dataclass(frozen=True)
class Obstacles:
    """Static obstacles in the xy plane. Obstacle order everywhere: boxes first, then circles."""

    boxes: np.ndarray  # (K, 5) [cx, cy, half_x, half_y, yaw]
    circles: np.ndarray  # (C, 3) [cx, cy, radius]

    @staticmethod
    def empty() -> Obstacles:
        return Obstacles(np.zeros((0, 5)), np.zeros((0, 3)))

    def __len__(self) -> int:
        return len(self.boxes) + len(self.circles)

    @cached_property
    def centres(self) -> np.ndarray:
        """(O, 2) obstacle centres."""
        return np.concatenate([self.boxes[:, :2], self.circles[:, :2]])

    @cached_property
    def bounding_radius(self) -> np.ndarray:
        """(O,) radius of a circle around each obstacle."""
        return np.concatenate([np.hypot(self.boxes[:, 2], self.boxes[:, 3]), self.circles[:, 2]])

    def nearest(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) points -> (N, O) surface distances and (N, O, 2) unit directions obstacle -> point."""
        px, py = pos[:, 0, None], pos[:, 1, None]
        bd, bx, by = _box_nearest(px, py, self.boxes[None])
        cd, cx, cy = _circle_nearest(px, py, self.circles[None])
        dirs = np.stack([np.concatenate([bx, cx], axis=1), np.concatenate([by, cy], axis=1)], axis=-1)
        return np.concatenate([bd, cd], axis=1), dirs

    def clearance(self, pos: np.ndarray) -> np.ndarray:
        """(N, 2) points -> (N,) distance to the nearest obstacle surface (inf without obstacles)."""
        if len(self) == 0:
            return np.full(len(pos), np.inf)
        return self.nearest(pos)[0].min(axis=1)

    def nearest_pairs(self, pos: np.ndarray, obstacle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pairs: (P, 2) points and (P,) obstacle indices -> (P,) distances and (P, 2) unit directions."""
        k = len(self.boxes)
        dist, dirs = np.zeros(len(pos)), np.zeros((len(pos), 2))
        b = obstacle < k
        if b.any():
            d, ux, uy = _box_nearest(pos[b, 0], pos[b, 1], self.boxes[obstacle[b]])
            dist[b], dirs[b, 0], dirs[b, 1] = d, ux, uy
        if (~b).any():
            d, ux, uy = _circle_nearest(pos[~b, 0], pos[~b, 1], self.circles[obstacle[~b] - k])
            dist[~b], dirs[~b, 0], dirs[~b, 1] = d, ux, uy
        return dist, dirs


def _normalize(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    length = np.hypot(v[..., 0], v[..., 1])
    return v / np.maximum(length, 1e-12)[..., None], length


def social_force_step(
    cfg: SocialForceConfig,
    pos: np.ndarray,  # (N, 2) walkers
    vel: np.ndarray,  # (N, 2)
    goal: np.ndarray,  # (N, 2)
    v0: np.ndarray,  # (N,) preferred speed, m/s
    group,  # (N,) group index, -1 when alone, or a precomputed GroupIndex
    src_pos: np.ndarray,  # (M, 2) other agents exerting the social force
    src_vel: np.ndarray,  # (M, 2)
    obstacles: Obstacles,
    dt: float,  # s
) -> np.ndarray:
    """One behaviour step. Returns the (N, 2) new velocities (the caller integrates positions)."""
    n = len(pos)
    if n == 0:
        return np.zeros((0, 2))
    force = desired_force(cfg, pos, vel, goal, v0)
    force += social_force(cfg, pos, vel, src_pos, src_vel, cfg.interaction_range)
    force += obstacle_force(cfg, pos, obstacles)
    groups = group if isinstance(group, GroupIndex) else GroupIndex.build(group)
    if groups.active.any():
        force += group_forces(cfg, pos, goal, groups)
    new_vel = vel + dt * force
    speed = np.hypot(new_vel[:, 0], new_vel[:, 1])
    cap = cfg.max_speed_factor * v0
    scale = np.where(speed > cap, cap / np.maximum(speed, 1e-12), 1.0)
    return new_vel * scale[:, None]


def desired_force(cfg, pos, vel, goal, v0) -> np.ndarray:
    e, dist = _normalize(goal - pos)  # (N, 2), (N,)
    reached = dist <= cfg.goal_threshold
    desired = np.where(reached[:, None], 0.0, e * v0[:, None])
    return (desired - vel) / cfg.tau


NEGLIGIBLE = -9.2  # exp(-9.2) = 1e-4: pairs whose exp(-d / B) is below this are skipped (force < 5e-4 m/s^2)


PRE_TEST_MIN_PAIRS = 512  # fewer pairs than this skip the distance pre-test of _pair_forces (same result)


def _pair_forces(cfg, dx, dy, dvx, dvy) -> tuple[np.ndarray, np.ndarray]:
    """Moussaid (2009) force components on i from j for flat arrays of pairs: position difference
    ``p_i - p_j`` and velocity difference ``v_j - v_i``. The angular terms are only evaluated for pairs whose
    distance factor ``exp(-d / B)`` is not negligible (both exponentials are bounded by it).

    Pairs that cannot pass that test are dropped first, cheaply: ``B = gamma |lambda dv + e| <= gamma (lambda |dv| +
    1)``, so ``-d / B > NEGLIGIBLE`` needs ``d < -NEGLIGIBLE gamma (lambda |dv| + 1)`` (checked with 1 % slack); the
    others are computed exactly as without the pre-test."""
    fx, fy = np.zeros(len(dx)), np.zeros(len(dx))
    d2 = dx * dx + dy * dy
    if len(dx) >= PRE_TEST_MIN_PAIRS:
        bound = (-NEGLIGIBLE * cfg.gamma * 1.01) * (cfg.lambda_importance * np.sqrt(dvx * dvx + dvy * dvy) + 1.0) + 1e-9
        pre = np.flatnonzero(d2 < bound * bound)  # (Q,) pairs that can pass the NEGLIGIBLE test
        dx, dy, dvx, dvy, d2 = dx[pre], dy[pre], dvx[pre], dvy[pre], d2[pre]
    else:  # few pairs: the pre-test costs more than it saves
        pre = np.arange(len(dx))
    dist = np.sqrt(d2)  # (np.hypot is several times slower)
    inv = 1.0 / np.maximum(dist, 1e-12)
    ex, ey = dx * inv, dy * inv
    ix = cfg.lambda_importance * dvx + ex  # interaction vector
    iy = cfg.lambda_importance * dvy + ey
    ilen = np.sqrt(ix * ix + iy * iy)
    B = np.maximum(cfg.gamma * ilen, 1e-9)
    base = -dist / B
    sel = np.flatnonzero(base > NEGLIGIBLE)
    keep = pre[sel]
    ex, ey, ix, iy, ilen, B, base = ex[sel], ey[sel], ix[sel], iy[sel], ilen[sel], B[sel], base[sel]
    iinv = 1.0 / np.maximum(ilen, 1e-12)
    ix *= iinv
    iy *= iinv
    theta = np.arctan2(ex * iy - ey * ix, ex * ix + ey * iy)  # angle from e to the interaction direction
    bt = B * theta
    f_vel = np.exp(base - (cfg.n_prime * bt) ** 2)
    f_ang = -np.sign(theta) * np.exp(base - (cfg.n * bt) ** 2)
    fx[keep] = f_vel * ix - f_ang * iy  # left normal of (ix, iy) is (-iy, ix)
    fy[keep] = f_vel * iy + f_ang * ix
    return fx, fy


def social_force(cfg, pos, vel, src_pos, src_vel, cutoff: float = np.inf) -> np.ndarray:
    """Moussaid (2009) force on each walker from every other walker and source, summed. (N, 2).

    Same result as ``social_force_reference`` (within 5e-4 m/s^2 per pair, see ``NEGLIGIBLE``) when ``cutoff`` is
    infinite. Walker pairs farther apart than
    ``cutoff`` (m) are skipped, found with a k-d tree: for walking speeds their force is below a few hundredths of
    m/s^2 at 10 m (two walkers closing at 2.6 m/s: 5.1 exp(-10 / 2.2) = 0.05), and skipping them makes the cost
    grow with the local density instead of with N^2. Sources (robot, vehicles, standing people) are always all
    counted, since fast movers push from far away."""
    n, m = len(pos), len(src_pos)
    fx, fy = np.zeros(n), np.zeros(n)
    parts = []  # (i, dx, dy, dvx, dvy) of the walker pairs, then of the source pairs: one _pair_forces call for both
    mirrored = False  # walker pairs given once (i < j): the force on j from i is the exact negation
    if n > 1:
        if np.isfinite(cutoff):
            pairs = cKDTree(pos).query_pairs(cutoff, output_type="ndarray")  # (P, 2), i < j
            i, j = pairs[:, 0], pairs[:, 1]
            mirrored = True
        else:
            i, j = np.divmod(np.flatnonzero(~np.eye(n, dtype=bool)), n)
        parts.append((i, pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], vel[j, 0] - vel[i, 0], vel[j, 1] - vel[i, 1]))
    if m:
        # only pairs that can pass the NEGLIGIBLE test: d / B < -NEGLIGIBLE with B <= gamma (lambda (|v_i| + |v_j|) + 1)
        walker_speed = np.sqrt(vel[:, 0] ** 2 + vel[:, 1] ** 2).max()
        src_speed = np.sqrt(src_vel[:, 0] ** 2 + src_vel[:, 1] ** 2)
        reach = -NEGLIGIBLE * cfg.gamma * (cfg.lambda_importance * (walker_speed + src_speed) + 1.0)  # (M,) m
        dx = pos[:, 0, None] - src_pos[None, :, 0]  # (N, M)
        dy = pos[:, 1, None] - src_pos[None, :, 1]
        flat = np.flatnonzero(dx * dx + dy * dy < reach * reach)  # row-major pairs (2-d nonzero is slower)
        i, j = np.divmod(flat, m)
        parts.append((i, dx.ravel()[flat], dy.ravel()[flat], src_vel[j, 0] - vel[i, 0], src_vel[j, 1] - vel[i, 1]))
    if parts:
        args = [np.concatenate(a) for a in zip(*parts, strict=True)] if len(parts) > 1 else parts[0]
        px, py = _pair_forces(cfg, *args[1:])  # elementwise, so the same values as one call per part
        start = 0
        for k, (i, *_) in enumerate(parts):  # summed part by part, in the same order as separate calls
            stop = start + len(i)
            wx, wy = px[start:stop], py[start:stop]
            if k == 0 and mirrored:
                # p_i - p_j and v_j - v_i change sign, so do e and the interaction vector, theta does not: the
                # force on j from i is -f exactly (IEEE rounding is symmetric). Both directions, in the order
                # (i, j) then (j, i), as the pair list of both directions was summed.
                i, wx, wy = np.concatenate([i, pairs[:, 1]]), np.concatenate([wx, -wx]), np.concatenate([wy, -wy])
            fx += np.bincount(i, weights=wx, minlength=n)
            fy += np.bincount(i, weights=wy, minlength=n)
            start = stop
    return cfg.social_factor * np.stack([fx, fy], axis=1)


def social_force_reference(cfg, pos, vel, src_pos, src_vel) -> np.ndarray:
    """Moussaid (2009) force on each walker from every other walker and source, summed. (N, 2).

    Readable reference, written like PySocialForce with (N, A, 2) vector arrays; ``social_force`` is the same
    computation on separate x / y component arrays (about 5x faster), and the tests compare the two."""
    n = len(pos)
    all_pos = np.concatenate([pos, src_pos])  # (A, 2), A = N + M
    all_vel = np.concatenate([vel, src_vel])
    diff_dir, diff_len = _normalize(pos[:, None, :] - all_pos[None, :, :])  # (N, A, 2): from j towards i
    vel_diff = all_vel[None, :, :] - vel[:, None, :]  # (N, A, 2): v_j - v_i
    inter_dir, inter_len = _normalize(cfg.lambda_importance * vel_diff + diff_dir)
    theta = np.arctan2(inter_dir[..., 1], inter_dir[..., 0]) - np.arctan2(diff_dir[..., 1], diff_dir[..., 0])
    theta = (theta + np.pi) % (2 * np.pi) - np.pi  # wrapped (see module docstring)
    B = np.maximum(cfg.gamma * inter_len, 1e-9)
    base = -diff_len / B
    f_vel = np.exp(base - (cfg.n_prime * B * theta) ** 2)
    f_ang = -np.sign(theta) * np.exp(base - (cfg.n * B * theta) ** 2)
    left = np.stack([-inter_dir[..., 1], inter_dir[..., 0]], axis=-1)
    f = f_vel[..., None] * inter_dir + f_ang[..., None] * left  # (N, A, 2)
    f[np.arange(n), np.arange(n)] = 0.0  # no force on oneself
    return cfg.social_factor * f.sum(axis=1)


def obstacle_force(cfg, pos, obstacles: Obstacles) -> np.ndarray:
    """Sum of ``exp(-(d - r) / sigma)`` pushes away from every obstacle whose surface is within the threshold.
    Only obstacles whose bounding circle is within reach are measured exactly. (N, 2)."""
    if len(obstacles) == 0 or len(pos) == 0:
        return np.zeros_like(pos)
    reach = obstacles.bounding_radius + cfg.obstacle_threshold + cfg.radius  # (O,)
    dx = pos[:, 0, None] - obstacles.centres[None, :, 0]
    dy = pos[:, 1, None] - obstacles.centres[None, :, 1]
    cand_i, cand_o = np.divmod(np.flatnonzero(dx * dx + dy * dy < reach * reach), len(reach))  # row-major
    force = np.zeros_like(pos)
    if len(cand_i) == 0:
        return force
    dist, dirs = obstacles.nearest_pairs(pos[cand_i], cand_o)  # (P,), (P, 2)
    near = dist < cfg.obstacle_threshold + cfg.radius
    mag = np.where(near, np.exp(-(dist - cfg.radius) / cfg.obstacle_sigma), 0.0)
    force[:, 0] = np.bincount(cand_i, weights=mag * dirs[:, 0], minlength=len(pos))
    force[:, 1] = np.bincount(cand_i, weights=mag * dirs[:, 1], minlength=len(pos))
    return cfg.obstacle_factor * force


def obstacle_force_reference(cfg, pos, obstacles: Obstacles) -> np.ndarray:
    """Readable reference of ``obstacle_force``: every walker against every obstacle. (N, 2)."""
    if len(obstacles) == 0:
        return np.zeros_like(pos)
    dist, dirs = obstacles.nearest(pos)  # (N, O), (N, O, 2)
    near = dist < cfg.obstacle_threshold + cfg.radius
    mag = np.where(near, np.exp(-(dist - cfg.radius) / cfg.obstacle_sigma), 0.0)
    return cfg.obstacle_factor * (mag[..., None] * dirs).sum(axis=1)


@dataclass(frozen=True)
class GroupIndex:
    """Who walks with whom, precomputed once (groups never change): members, sizes and member pairs."""

    gid: np.ndarray  # (N,) group index, 0 for agents alone (masked by `active`)
    active: np.ndarray  # (N,) bool: in a group of two or more
    size: np.ndarray  # (N,) members in the agent's group (1 when alone)
    n_groups: int
    pair_i: np.ndarray  # (P,) ordered pairs of members of the same group
    pair_j: np.ndarray  # (P,)

    @staticmethod
    def build(group: np.ndarray) -> GroupIndex:
        group = np.asarray(group)
        in_group = group >= 0
        gid = np.where(in_group, group, 0)
        n_groups = int(gid.max()) + 1 if len(gid) else 0
        count = np.bincount(gid[in_group], minlength=n_groups)
        size = np.where(in_group, count[gid] if len(gid) else 0, 1)
        active = in_group & (size > 1)
        i, j = np.nonzero((group[:, None] == group[None, :]) & active[:, None] & active[None, :])
        keep = i != j
        return GroupIndex(gid, active, size, n_groups, i[keep], j[keep])


def group_forces(cfg, pos, goal, group) -> np.ndarray:
    """Coherence, repulsion and gaze forces within groups. ``group``: (N,) group indices (-1 alone) or a
    precomputed ``GroupIndex``. (N, 2)."""
    groups = group if isinstance(group, GroupIndex) else GroupIndex.build(group)
    force = np.zeros_like(pos)
    active, gid, size = groups.active, groups.gid, groups.size.astype(float)
    if not np.any(active):
        return force
    members = np.flatnonzero(active)
    sum_x = np.bincount(gid[members], weights=pos[members, 0], minlength=groups.n_groups)
    sum_y = np.bincount(gid[members], weights=pos[members, 1], minlength=groups.n_groups)
    com = np.stack([sum_x[gid], sum_y[gid]], axis=1) / size[:, None]  # (N, 2) centre of the group
    # coherence: softened pull towards the centre (PySocialForce GroupCoherenceForceAlt)
    to_com = com - pos
    threshold = (size - 1) / 2
    soft = (np.tanh(np.sqrt(to_com[:, 0] ** 2 + to_com[:, 1] ** 2) - threshold) + 1) / 2
    force += cfg.group_coherence * np.where(active[:, None], to_com * soft[:, None], 0.0)
    # repulsion between members closer than the threshold
    i, j = groups.pair_i, groups.pair_j
    if len(i):
        dx, dy = pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1]  # self - other
        close = np.sqrt(dx * dx + dy * dy) < cfg.group_repulsion_threshold
        force[:, 0] += cfg.group_repulsion * np.bincount(i, weights=dx * close, minlength=len(pos))
        force[:, 1] += cfg.group_repulsion * np.bincount(i, weights=dy * close, minlength=len(pos))
    # gaze: turning the head further than the field of view towards the others' centre slows the agent down
    others_com = (com * size[:, None] - pos) / np.maximum(size - 1, 1)[:, None]
    com_dir, _ = _normalize(others_com - pos)
    walk_dir, _ = _normalize(goal - pos)
    angle = np.degrees(np.arccos(np.clip((com_dir * walk_dir).sum(axis=1), -1.0, 1.0)))
    rotation = np.radians(np.maximum(angle - cfg.group_gaze_fov, 0.0))
    force += cfg.group_gaze * np.where(active[:, None], -rotation[:, None] * walk_dir, 0.0)
    return force
