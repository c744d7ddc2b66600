import numpy as np
import torch

from perception.detection.projection import cell_centres, i2l_assign, project, with_neighbours
from perception.detection.synthetic import default_camera


def _l2i():
    return torch.tensor(default_camera(480, 640).lidar2img, dtype=torch.float32)


def test_projection_of_known_points():
    cam = default_camera(480, 640)
    k = cam.intrinsics
    pts = torch.tensor([[5.0, 0.0, 0.0], [4.0, 1.0, -0.5], [-3.0, 0.0, 0.0]])
    uv, depth = project(pts, _l2i()[None, None].expand(3, 1, 4, 4))
    # camera x right = -y_lidar, y down = -z_lidar, z forward = x_lidar
    np.testing.assert_allclose(uv[0, 0].numpy(), [k[0, 2], k[1, 2]], atol=1e-3)
    np.testing.assert_allclose(uv[1, 0].numpy(), [k[0, 2] - k[0, 0] / 4, k[1, 2] + 0.5 * k[1, 1] / 4], atol=1e-3)
    np.testing.assert_allclose(depth[:, 0].numpy(), [5.0, 4.0, -3.0], atol=1e-5)


def test_cell_centres_cover_the_range():
    c = cell_centres(torch.tensor([[0, 0, 0], [9, 19, 3]]), (0.0, -5.0, -1.0, 10.0, 5.0, 3.0), (10, 20, 4))
    np.testing.assert_allclose(c.numpy(), [[0.5, -4.75, -0.5], [9.5, 4.75, 2.5]])


def test_neighbours_include_empty_cells_inside_the_grid():
    xyz, b = with_neighbours(torch.tensor([[0, 0, 0], [5, 5, 5]]), torch.tensor([0, 1]), (10, 10, 10))
    assert len(xyz) == 8 + 27
    assert ((xyz >= 0) & (xyz < 10)).all()
    assert (b == 0).sum() == 8


def test_i2l_picks_front_most_of_the_three_nearest_within_radius():
    # one camera, a 2 x 3 patch grid of stride 16; candidates projected around patch (u=1, v=0), centre (24, 8) px
    uv = torch.tensor([[24.0, 8.0], [26.0, 9.0], [22.0, 7.0], [25.0, 8.0], [40.0, 24.0]])[:, None]  # (M, 1, 2)
    depth = torch.tensor([[5.0], [3.0], [7.0], [2.0], [1.0]])
    patch, cand, off = i2l_assign(uv, depth, torch.zeros(5, dtype=torch.long), 1, (2, 3), 16, radius=0.3, k=3)
    by_patch = dict(zip(patch.tolist(), cand.tolist(), strict=True))
    # patch 1: distances (patch units) 0, .14, .14, .06 -> nearest three are 0, 3 and one of (1, 2); 3 is front-most
    assert by_patch[1] == 3
    # candidate 4 at (40, 24) px = patch point (2.5, 1.5): centre of patch (u=2, v=1) -> id 1 * 3 + 2 = 5
    assert by_patch[5] == 4
    assert set(by_patch) == {1, 5}  # all other patches have no candidate within the radius
    np.testing.assert_allclose(off[patch.tolist().index(1)].numpy(), [1 / 16, 0.0], atol=1e-6)


def test_i2l_ignores_points_behind_the_camera():
    uv = torch.tensor([[8.0, 8.0]])[:, None]
    patch, _, _ = i2l_assign(uv, torch.tensor([[-2.0]]), torch.zeros(1, dtype=torch.long), 1, (1, 1), 16, 1.0, 3)
    assert len(patch) == 0


def test_l2i_keeps_voxels_inside_each_view_with_their_patch():
    from perception.detection.projection import l2i_assign

    front = default_camera(480, 640)
    # second camera looking backwards (-x): rotate the LiDAR frame by pi about z first
    rz = np.diag([-1.0, -1.0, 1.0, 1.0])
    back = front.lidar2cam @ rz
    l2i = torch.tensor(np.stack([front.intrinsics @ front.lidar2cam[:3], front.intrinsics @ back[:3]]))
    l2i = torch.cat([l2i, torch.tensor([[[0, 0, 0, 1.0]]]).expand(2, 1, 4)], 1).float()  # (2, 4, 4)
    centres = torch.tensor([[5.0, 0.0, 0.0], [-5.0, 0.0, 0.0], [5.0, 50.0, 0.0], [0.0, 5.0, 0.0]])
    vi, vj, pu, pv = l2i_assign(centres, l2i[None].expand(4, 2, 4, 4), (480, 640), 16)
    got = sorted(zip(vi.tolist(), vj.tolist(), pu.tolist(), pv.tolist(), strict=True))
    cu, cv = int(front.intrinsics[0, 2] // 16), int(front.intrinsics[1, 2] // 16)
    # straight ahead -> front camera principal point; straight behind -> back camera; far left and beside: no view
    assert got == [(0, 0, cu, cv), (1, 1, cu, cv)]
