import dataclasses

import numpy as np
import torch

from perception.detection.config import VoxelConfig, tiny
from perception.detection.mda import MDA, bilinear_lookup_ref, bilinear_sample, project_points


def test_bilinear_sample_equals_direct_lookup():
    g = torch.Generator().manual_seed(0)
    fmap = torch.randn(1, 5, 7, 9, generator=g)
    xy = torch.rand(1, 40, 2, generator=g) * 1.2 - 0.1  # some outside the map
    fast = bilinear_sample(fmap, xy)  # (1, 5, 40)
    ref = bilinear_lookup_ref(fmap[0], xy[0])
    torch.testing.assert_close(fast[0], ref, rtol=1e-5, atol=1e-5)


def test_bilinear_sample_reads_cell_centres_exactly():
    fmap = torch.arange(12.0).view(1, 1, 3, 4)
    xy = torch.tensor([[[(2 + 0.5) / 4, (1 + 0.5) / 3]]])  # centre of cell (x=2, y=1)
    assert bilinear_sample(fmap, xy).item() == fmap[0, 0, 1, 2].item()


def _mda_on_constructed_bev(point_range):
    cfg = tiny()
    cfg = dataclasses.replace(
        cfg,
        use_camera=False,
        voxel=VoxelConfig(point_range=point_range, voxel_size=(0.15, 0.15, 0.2)),
        decoder=dataclasses.replace(cfg.decoder, num_heads=1, num_points=1, dropout=0.0),
    )
    torch.manual_seed(0)
    mda = MDA(cfg, bev_channels=1).eval()
    with torch.no_grad():
        mda.offsets.bias.zero_()  # sample exactly at the reference point
        mda.bev_value.weight.fill_(1.0)
        mda.bev_value.bias.zero_()
    # BEV map whose value is the metric x of each cell centre
    x0, y0, _, x1, y1, _ = point_range
    nx, ny = 16, 16
    xs = x0 + (torch.arange(nx) + 0.5) * (x1 - x0) / nx
    bev = xs[None, None, None, :].expand(1, 1, ny, nx).contiguous()
    target = torch.tensor([[[x0 + 0.3 * (x1 - x0), y0 + 0.6 * (y1 - y0), 0.0]]])
    ref = (target - torch.tensor(point_range[:3])) / (torch.tensor(point_range[3:]) - torch.tensor(point_range[:3]))
    q = torch.zeros(1, 1, cfg.decoder.d_model)
    pts = mda.sampling_points(q, ref)
    v = bilinear_sample(bev, (pts[..., :2] - mda.origin[:2]) / mda.size[:2])
    return v.item(), target[0, 0, 0].item(), pts


def test_bev_sampling_subtracts_the_range_origin():
    # a range that does not start at 0 (the released code forgot the origin and sampled half a map away)
    got, want, pts = _mda_on_constructed_bev((-6.0, -6.0, -1.0, 6.0, 6.0, 2.0))
    assert abs(got - want) < 1e-4
    got, want, _ = _mda_on_constructed_bev((0.0, -4.8, -1.0, 9.6, 4.8, 2.0))
    assert abs(got - want) < 1e-4


def test_sampling_points_are_not_modified_by_normalisation():
    _, _, pts = _mda_on_constructed_bev((-6.0, -6.0, -1.0, 6.0, 6.0, 2.0))
    np.testing.assert_allclose(pts[0, 0, 0, :2].detach().numpy(), [-6 + 3.6, -6 + 7.2], atol=1e-5)


def test_image_projection_of_sampling_points():
    from perception.detection.synthetic import default_camera

    cam = default_camera(480, 640)
    l2i = torch.tensor(cam.lidar2img, dtype=torch.float32)[None, None]
    pts = torch.tensor([[[[5.0, 0.0, 0.0], [5.0, 50.0, 0.0], [-5.0, 0.0, 0.0]]]])  # (1, 1, 3, 3)
    uv, valid = project_points(pts, l2i, (480, 640))
    np.testing.assert_allclose(
        uv[0, 0, 0, 0].numpy(), [cam.intrinsics[0, 2] / 640, cam.intrinsics[1, 2] / 480], atol=1e-5
    )
    assert valid[0, 0, 0].tolist() == [True, False, False]


def test_mda_output_shape_and_camera_weighting():
    cfg = tiny(num_cameras=2)
    torch.manual_seed(0)
    mda = MDA(cfg, bev_channels=12).eval()
    b, q, d = 2, 5, cfg.decoder.d_model
    h, w = cfg.image.image_hw
    images = [torch.randn(b * 2, d, h // s, w // s) for s in (8, 16, 32)]
    from perception.detection.synthetic import default_camera

    l2i = torch.tensor(default_camera(h, w).lidar2img, dtype=torch.float32).expand(b, 2, 4, 4)
    out = mda(torch.randn(b, q, d), torch.zeros(b, q, d), torch.rand(b, q, 3), torch.randn(b, 12, 8, 8), images, l2i)
    assert out.shape == (b, q, d) and torch.isfinite(out).all()
