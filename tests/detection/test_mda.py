import dataclasses

import numpy as np
import pytest
import torch

from perception.detection.config import tiny
from perception.detection.mda import MDA, bilinear_lookup_ref, bilinear_sample, project_points
from perception.detection.synthetic import default_camera

H, W = tiny().image.image_hw  # 64 x 96 pixels
TINY_RANGE = tiny().voxel.point_range  # (0, -4.8, -1, 9.6, 4.8, 2): the y origin is not 0
SYMMETRIC_RANGE = (-4.8, -4.8, -1.0, 4.8, 4.8, 2.0)  # both x and y origins non-zero, the camera can look both ways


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


def test_image_projection_of_sampling_points():
    cam = default_camera(480, 640)
    l2i = torch.tensor(cam.lidar2img, dtype=torch.float32)[None, None]
    pts = torch.tensor([[[[5.0, 0.0, 0.0], [5.0, 50.0, 0.0], [-5.0, 0.0, 0.0]]]])  # (1, 1, 3, 3)
    uv, valid = project_points(pts, l2i, (480, 640))
    np.testing.assert_allclose(
        uv[0, 0, 0, 0].numpy(), [cam.intrinsics[0, 2] / 640, cam.intrinsics[1, 2] / 480], atol=1e-5
    )
    assert valid[0, 0, 0].tolist() == [True, False, False]


# --- MDA.forward on constructed inputs ------------------------------------------------------------------------------
#
# A "transparent" MDA: zero sampling offsets (every query samples exactly at its reference point), zero attention-weight
# layers (uniform weights: with one head and one point per level the BEV weight is 1 and each of the L image levels
# gets 1/L), identity value projections and out_proj = [I | I]. With a zero query, forward() then returns
#     v_img + v_bev = sum over cameras of mean over levels of image[uv]  +  bev[(p - origin) / size]
# which every test below compares against lookups computed independently of mda.py's own geometry.


def _cfg(point_range=TINY_RANGE, use_camera=True, num_cameras=1, multi_scale=False):
    cfg = tiny(num_cameras)
    dec = dataclasses.replace(cfg.decoder, num_heads=1, num_points=1, dropout=0.0, multi_scale=multi_scale)
    voxel = dataclasses.replace(cfg.voxel, point_range=tuple(point_range))
    return dataclasses.replace(cfg, use_camera=use_camera, voxel=voxel, decoder=dec)


def _transparent_mda(cfg) -> MDA:
    torch.manual_seed(0)
    d = cfg.decoder.d_model
    mda = MDA(cfg, bev_channels=d).eval()
    eye = torch.eye(d)
    with torch.no_grad():
        for lin in (mda.offsets, mda.bev_weights) + ((mda.img_weights,) if cfg.use_camera else ()):
            lin.weight.zero_()
            lin.bias.zero_()
        for lin in (mda.bev_value,) + ((mda.img_value,) if cfg.use_camera else ()):
            lin.weight.copy_(eye)
            lin.bias.zero_()
        mda.out_proj.weight.copy_(torch.cat([eye, eye], 1) if cfg.use_camera else eye)
        mda.out_proj.bias.zero_()
    return mda


def _run(mda, ref, bev, images=(), l2i=None):
    """ref (B, Q, 3) normalised -> (B, Q, d) with a zero query and zero query_pos."""
    b, q, _ = ref.shape
    d = mda.out_proj.out_features
    z = torch.zeros(b, q, d)
    with torch.no_grad():
        return mda(z, z, ref.float(), bev, list(images), l2i)


def _to_ref(p_metric, point_range):
    """(..., 3) metres -> normalised reference points, float32 (computed independently of mda.py)."""
    lo, hi = np.asarray(point_range[:3]), np.asarray(point_range[3:])
    return torch.tensor((np.asarray(p_metric) - lo) / (hi - lo), dtype=torch.float32)


def _lidar2img(cx_shift=0.0, cy_shift=0.0):
    """The default forward camera (at the LiDAR origin) for the tiny image, principal point shifted by pixels."""
    cam = default_camera(H, W)
    cam.intrinsics = cam.intrinsics.copy()
    cam.intrinsics[0, 2] += cx_shift
    cam.intrinsics[1, 2] += cy_shift
    return cam.lidar2img  # (4, 4) float64


def _unproject(m, px, py, depth):
    """The LiDAR point that ``m`` (4, 4) projects to pixel (px, py) at ``depth`` (may be negative: behind)."""
    return (np.linalg.inv(m) @ np.array([px * depth, py * depth, depth, 1.0]))[:3]


def _project(m, p):
    """Pixel (u, v) and depth of LiDAR point p through m (4, 4)."""
    c = m @ np.append(p, 1.0)
    return c[0] / c[2], c[1] / c[2], c[2]


def _images(g, batch_cams, d):
    """Random image features at strides 8, 16, 32 of the tiny image, (B*J, d, h, w) each."""
    return [torch.randn(batch_cams, d, H // s, W // s, generator=g) for s in (8, 16, 32)]


@pytest.mark.parametrize(
    "point_range",
    [TINY_RANGE, SYMMETRIC_RANGE, (2.4, -4.8, -1.0, 12.0, 4.8, 2.0)],  # y0 = -4.8; x0 = y0 = -4.8; x0 = 2.4, y0 = -4.8
)
def test_mda_reads_the_bev_feature_of_the_cell_under_its_reference_point(point_range):
    """Through MDA.forward, a query whose reference point lies at the centre of BEV cell (ix, iy) gets exactly that
    cell's feature, for every cell of a random map, on ranges whose x and/or y origin is not 0.

    Catches the released bug (BEV points divided by the range without subtracting the origin): with y0 = -4.8 every
    query would read the cell half a map away in y (or zeros off the map); with x0 != 0 the x lookup shifts too.
    Also catches x/y swapped in the lookup (the map is 8 x 10, not square) and any other cell-mapping error.
    """
    mda = _transparent_mda(_cfg(point_range, use_camera=False))
    d = mda.out_proj.out_features
    ny, nx = 8, 10
    bev = torch.randn(1, d, ny, nx, generator=torch.Generator().manual_seed(1))
    iy, ix = torch.meshgrid(torch.arange(ny), torch.arange(nx), indexing="ij")
    iy, ix = iy.flatten(), ix.flatten()
    ref = torch.stack([(ix + 0.5) / nx, (iy + 0.5) / ny, torch.full_like(ix, 0.5, dtype=torch.float32)], -1)[None]
    out = _run(mda, ref, bev)
    torch.testing.assert_close(out[0], bev[0, :, iy, ix].T, rtol=1e-5, atol=1e-5)


def test_mda_bev_single_feature_is_read_at_its_cell_and_not_half_a_map_away():
    """A BEV map that is zero except for one distinctive vector at cell (ix=3, iy=1) on the tiny range (y0 = -4.8):
    a query on that cell reads the vector, a query on a far cell reads zero, and a query on the cell half a map
    further in y (iy=5) reads zero.

    Catches the missing origin subtraction concretely: (p - 0) / size puts the query at iy=5 onto normalised
    y = 5.5/8 - 0.5 = cell 1, i.e. the released code would return the vector there and zero on the true cell.
    """
    mda = _transparent_mda(_cfg(TINY_RANGE, use_camera=False))
    d = mda.out_proj.out_features
    ny, nx = 8, 10
    bev = torch.zeros(1, d, ny, nx)
    vec = torch.linspace(1.0, 2.0, d)
    bev[0, :, 1, 3] = vec
    cells = [(3, 1), (8, 6), (3, 5)]  # the cell; far away; half a map further in y
    ref = torch.tensor([[[(x + 0.5) / nx, (y + 0.5) / ny, 0.5] for x, y in cells]])
    out = _run(mda, ref, bev)[0]
    torch.testing.assert_close(out[0], vec, rtol=1e-5, atol=1e-5)
    assert out[1].abs().max() == 0 and out[2].abs().max() == 0


def test_mda_sampling_offsets_are_metric_and_applied_before_normalisation():
    """A sampling offset of one BEV cell in metres (+0.96 m in x, -1.2 m in y on the 8 x 10 map of the tiny range)
    moves the lookup exactly one cell: a query on cell (ix, iy) reads cell (ix + 1, iy - 1).

    Catches offsets added in normalised units, or normalisation by the wrong size, or an origin applied twice.
    """
    mda = _transparent_mda(_cfg(TINY_RANGE, use_camera=False))
    d = mda.out_proj.out_features
    ny, nx = 8, 10
    with torch.no_grad():
        mda.offsets.bias.copy_(torch.tensor([9.6 / nx, -9.6 / ny, 0.3]))
    bev = torch.randn(1, d, ny, nx, generator=torch.Generator().manual_seed(2))
    cells = [(0, 1), (4, 4), (8, 7)]
    ref = torch.tensor([[[(x + 0.5) / nx, (y + 0.5) / ny, 0.5] for x, y in cells]])
    out = _run(mda, ref, bev)[0]
    want = torch.stack([bev[0, :, y - 1, x + 1] for x, y in cells])
    torch.testing.assert_close(out, want, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("multi_scale", [False, True])
def test_mda_reads_the_image_feature_at_the_pixel_its_reference_point_projects_to(multi_scale):
    """Reference points built by back-projecting the 24 stride-16 patch centres of the tiny image (at depths 3-7 m)
    read, through MDA.forward, exactly the image feature at that pixel (bilinear on every level; the mean of the three
    levels with multi_scale) plus the BEV feature under the point, with a random BEV map and random image features.

    Catches the released bug's second half: normalising the BEV points *in place* feeds scaled points
    ((x - x0) / size, ...) to the image projection, so the sampled pixels move. Also catches the BEV origin bug (the BEV
    term uses y0 = -4.8), a wrong lidar2img convention, or u / v swapped.
    """
    cfg = _cfg(TINY_RANGE, use_camera=True, multi_scale=multi_scale)
    mda = _transparent_mda(cfg)
    d = cfg.decoder.d_model
    g = torch.Generator().manual_seed(3)
    m = _lidar2img()
    pix = [((u + 0.5) * 16, (v + 0.5) * 16) for v in range(H // 16) for u in range(W // 16)]
    pts = np.stack([_unproject(m, px, py, 3.0 + 4.0 * i / len(pix)) for i, (px, py) in enumerate(pix)])
    ref = _to_ref(pts, TINY_RANGE)[None]
    bev = torch.randn(1, d, 8, 10, generator=g)
    images = _images(g, 1, d)
    out = _run(mda, ref, bev, images, torch.tensor(m, dtype=torch.float32)[None, None])[0]
    uv = torch.tensor([(px / W, py / H) for px, py in pix])
    levels = images if multi_scale else [images[1]]
    want_img = sum(bilinear_lookup_ref(f[0], uv) for f in levels) / len(levels)  # (d, Q)
    want_bev = bilinear_lookup_ref(bev[0], ref[0, :, :2])
    assert want_img.abs().mean() > 0.3  # the image term is not negligible
    torch.testing.assert_close(out, (want_img + want_bev).T, rtol=1e-4, atol=1e-4)
    if not multi_scale:  # on the stride-16 level a patch centre is a cell centre: exactly that patch's feature
        u, v = zip(*[(int(px // 16), int(py // 16)) for px, py in pix], strict=True)
        torch.testing.assert_close(want_img, images[1][0][:, list(v), list(u)], rtol=1e-5, atol=1e-5)


def test_mda_sums_the_views_each_camera_reading_its_own_features():
    """Batch of 2 samples x 2 cameras with different principal points (so a point lands on different pixels in each
    camera), random features per (sample, camera): the image term of each query is the sum over its sample's
    cameras of that camera's feature at that camera's projection.

    Catches a camera's weights or samples paired with another camera's features (b-major vs j-major flattening of the
    B*J image batch), views averaged or only one camera used, and samples of the batch mixed.
    """
    cfg = _cfg(TINY_RANGE, use_camera=True, num_cameras=2)
    mda = _transparent_mda(cfg)
    d = cfg.decoder.d_model
    g = torch.Generator().manual_seed(4)
    mats = [[_lidar2img(0, 0), _lidar2img(-20, 6)], [_lidar2img(12, -5), _lidar2img(25, 9)]]  # [b][j]
    pts = np.array([[4.0, 0.3, 0.2], [3.0, -0.4, -0.3], [6.0, 0.8, 0.5], [5.0, -0.2, 0.9], [3.5, 0.1, -0.6]])
    ref = _to_ref(pts, TINY_RANGE)[None].expand(2, -1, -1)
    bev = torch.zeros(2, d, 8, 10)
    images = _images(g, 4, d)
    l2i = torch.tensor(np.array(mats), dtype=torch.float32)  # (2, 2, 4, 4)
    out = _run(mda, ref, bev, images, l2i)
    for b in range(2):
        want = torch.zeros(d, len(pts))
        for j in range(2):
            proj = [_project(mats[b][j], p) for p in pts]
            assert all(0 < u < W and 0 < v < H and z > 0 for u, v, z in proj)  # every point seen by every camera
            uv = torch.tensor([(u / W, v / H) for u, v, _ in proj], dtype=torch.float32)
            want += bilinear_lookup_ref(images[1][b * 2 + j], uv)
        torch.testing.assert_close(out[b], want.T, rtol=1e-4, atol=1e-4)


def test_mda_reference_point_behind_the_camera_gets_no_image_contribution():
    """One camera at the LiDAR origin looking along +x, random BEV and image features, symmetric range (the points
    behind the camera are inside the BEV map). A point in front reads its pixel's image feature; two points behind
    the camera (negative depth) return exactly the BEV-only contribution, also after the image features are replaced:

    - the mirror -p of the front point: its homogeneous image coordinates are those of p negated, so a projection
      dividing by the raw depth without a depth test would read exactly p's pixel;
    - a point behind the camera whose image coordinates divided by the clamped depth (1e-5) land mid-image: only the
      ``depth > 0`` test of the validity mask keeps it out.

    Catches a missing or wrong-signed depth test in the validity mask (behind-camera points sampled as if in front).
    """
    cfg = _cfg(SYMMETRIC_RANGE, use_camera=True)
    mda = _transparent_mda(cfg)
    d = cfg.decoder.d_model
    g = torch.Generator().manual_seed(5)
    m = _lidar2img()
    front = _unproject(m, 72.0, 24.0, 3.0)
    mirror = -front
    grazing = (np.linalg.inv(m) @ np.array([48e-5, 32e-5, -2.0, 1.0]))[:3]  # depth -2 m, (u*d, v*d) ~ 0
    assert _project(m, mirror)[2] < 0 and _project(m, grazing)[2] < 0
    pts = np.stack([front, mirror, grazing])
    ref = _to_ref(pts, SYMMETRIC_RANGE)[None]
    bev = torch.randn(1, d, 8, 8, generator=g)
    l2i = torch.tensor(m, dtype=torch.float32)[None, None]
    images = _images(g, 1, d)
    out = _run(mda, ref, bev, images, l2i)[0]
    out2 = _run(mda, ref, bev, _images(g, 1, d), l2i)[0]
    bev_only = bilinear_lookup_ref(bev[0], ref[0, :, :2]).T  # (3, d)
    assert bev_only[1:].abs().mean() > 0.3  # the behind points are on the BEV map
    front_img = images[1][0, :, 1, 4]  # pixel (72, 24) is the centre of stride-16 patch (u=4, v=1)
    torch.testing.assert_close(out[0], bev_only[0] + front_img, rtol=1e-4, atol=1e-4)
    assert (out2[0] - out[0]).abs().max() > 0.1  # the front point does depend on the image
    torch.testing.assert_close(out[1:], bev_only[1:], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(out2[1:], bev_only[1:], rtol=1e-5, atol=1e-5)


def test_mda_each_cameras_parameters_weight_its_own_samples():
    """Three image levels, attention weights from query + MLP(camera parameters) made non-uniform, two cameras that
    both see the points; camera 0's features are zero, camera 1's random. Scaling a lidar2img by s > 0 changes the
    camera-parameter input but not the projection. Scaling camera 1's changes the output (its level weights come from
    its own parameters); scaling camera 0's leaves it unchanged (camera 0's weights multiply only camera 0's zero
    samples).

    Catches camera parameters that do not reach the weights, camera j's weights applied to another camera's samples,
    and softmax normalisation across cameras instead of within one camera's levels x points.
    """
    cfg = _cfg(TINY_RANGE, use_camera=True, num_cameras=2, multi_scale=True)
    mda = _transparent_mda(cfg)
    d = cfg.decoder.d_model
    g = torch.Generator().manual_seed(6)
    with torch.no_grad():
        mda.img_weights.weight.copy_(torch.randn(mda.img_weights.weight.shape, generator=g) * 3.0)
    mats = np.array([_lidar2img(0, 0), _lidar2img(-20, 6)])
    pts = np.array([[4.0, 0.3, 0.2], [3.0, -0.4, -0.3], [6.0, 0.8, 0.5]])
    ref = _to_ref(pts, TINY_RANGE)[None]
    bev = torch.zeros(1, d, 8, 10)
    images = _images(g, 2, d)
    for f in images:
        f[0] = 0.0  # camera 0 has no features
    query = torch.randn(1, len(pts), d, generator=g)

    def run(scale0, scale1):
        m = mats.copy()
        m[0] *= scale0
        m[1] *= scale1
        l2i = torch.tensor(m, dtype=torch.float32)[None]
        with torch.no_grad():
            return mda(query, torch.zeros_like(query), ref, bev, images, l2i) - query, l2i

    base, l2i = run(1.0, 1.0)
    scaled0, l2i0 = run(5.0, 1.0)
    scaled1, l2i1 = run(1.0, 5.0)
    p = mda.sampling_points(query, ref)
    for other in (l2i0, l2i1):  # scaling keeps every projection and validity
        torch.testing.assert_close(project_points(p, other, (H, W))[0], project_points(p, l2i, (H, W))[0])
        assert torch.equal(project_points(p, other, (H, W))[1], project_points(p, l2i, (H, W))[1])
    assert base.abs().mean() > 0.1
    torch.testing.assert_close(scaled0, base, rtol=1e-5, atol=1e-6)
    assert (scaled1 - base).abs().max() > 0.05 * base.abs().max()


def test_mda_output_shape_with_the_default_heads_and_points():
    """Smoke test of the full tiny MDA (4 heads, 4 points, 3 levels, 2 cameras): shape and finiteness."""
    cfg = tiny(num_cameras=2)
    torch.manual_seed(0)
    mda = MDA(cfg, bev_channels=12).eval()
    b, q, d = 2, 5, cfg.decoder.d_model
    images = [torch.randn(b * 2, d, H // s, W // s) for s in (8, 16, 32)]
    l2i = torch.tensor(default_camera(H, W).lidar2img, dtype=torch.float32).expand(b, 2, 4, 4)
    out = mda(torch.randn(b, q, d), torch.zeros(b, q, d), torch.rand(b, q, 3), torch.randn(b, 12, 8, 8), images, l2i)
    assert out.shape == (b, q, d) and torch.isfinite(out).all()
