import pytest
import torch

from perception.detection.config import VoxelConfig
from perception.detection.vfe import HardVFE
from perception.detection.voxelize import voxelize, voxelize_batch, voxelize_ref

CFG = VoxelConfig(point_range=(0.0, -2.0, -1.0, 4.0, 2.0, 1.0), voxel_size=(0.5, 0.5, 0.5), max_points_per_voxel=3)


def _points(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    pts = torch.rand(n, 4, generator=g)
    pts[:, 0] = pts[:, 0] * 5.0 - 0.5  # some outside the range
    pts[:, 1] = pts[:, 1] * 4.4 - 2.2
    pts[:, 2] = pts[:, 2] * 2.0 - 1.0
    return pts


def test_grid_is_derived_from_range_and_voxel_size():
    assert CFG.grid_size == (8, 8, 4)
    with pytest.raises(ValueError, match="not a multiple"):
        VoxelConfig(point_range=(0, 0, 0, 1.0, 1.0, 1.0), voxel_size=(0.3, 0.5, 0.5)).validate()


@pytest.mark.parametrize("max_voxels", [1000, 17])
def test_vectorised_voxelisation_equals_reference(max_voxels):
    pts = _points(600)
    v, c, n = voxelize(pts, CFG, max_voxels)
    vr, cr, nr = voxelize_ref(pts, CFG, max_voxels)
    assert v.shape == vr.shape and len(v) <= max_voxels
    torch.testing.assert_close(c, cr)
    torch.testing.assert_close(n, nr)
    torch.testing.assert_close(v, vr)


def test_voxel_points_lie_in_their_voxel():
    v, c, n = voxelize(_points(400), CFG, 1000)
    lo = torch.tensor(CFG.point_range[:3])
    for i in range(len(v)):
        idx = torch.floor((v[i, : n[i], :3] - lo) / torch.tensor(CFG.voxel_size)).long()
        assert (idx == c[i, [2, 1, 0]]).all()
        assert (v[i, n[i] :] == 0).all()
    assert n.max() <= CFG.max_points_per_voxel


def test_batch_coordinates_and_bad_input():
    v, c, n = voxelize_batch([_points(100, 0), _points(50, 1)], CFG, 1000)
    assert c.shape[1] == 4 and set(c[:, 0].tolist()) == {0, 1}
    with pytest.raises(ValueError, match="points must be"):
        voxelize(torch.zeros(5, 2), CFG, 10)


def test_vfe_shape_and_padding_invariance():
    torch.manual_seed(0)
    vfe = HardVFE(CFG).eval()
    v, c, n = voxelize_batch([_points(300)], CFG, 1000)
    out = vfe(v, n, c)
    assert out.shape == (len(v), 16)
    # garbage in the padded slots must not change the features
    v2 = v.clone()
    pad = torch.arange(v.shape[1])[None] >= n[:, None]
    v2[pad] = 123.0
    torch.testing.assert_close(vfe(v2, n, c), out)
