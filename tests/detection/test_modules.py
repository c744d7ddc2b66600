import dataclasses

import numpy as np
import torch
import torch.nn.functional as F

from perception.detection.bev_backbone import BEVBackbone, tokens_to_bev
from perception.detection.config import tiny, wheelchair
from perception.detection.image_encoder import ImageEncoder
from perception.detection.mamba import BiMamba, causal_depthwise_conv1d
from perception.detection.mme import MultiModalMambaEncoder, diffuse, merge_cells
from perception.detection.sparse_encoder import SparseEncoder
from perception.detection.synthetic import default_camera
from perception.ops.selective_scan_ref import selective_scan_ref


def test_image_encoder_strides_and_normalisation():
    cfg = tiny().image
    enc = ImageEncoder(cfg).eval()
    h, w = cfg.image_hw
    imgs = torch.randint(0, 255, (2, 1, h, w, 3), dtype=torch.uint8)
    outs = enc(imgs)
    assert [tuple(o.shape) for o in outs] == [(2, cfg.fpn_channels, h // s, w // s) for s in (8, 16, 32)]
    x = enc.normalise(imgs)
    rgb = imgs[0, 0, 0, 0].float()
    # channel 0 is blue after normalisation
    assert abs(x[0, 0, 0, 0].item() - (rgb[2].item() - cfg.mean_bgr[0]) / cfg.std_bgr[0]) < 1e-5


def test_convnext_nano_sizes():
    cfg = wheelchair().image
    enc = ImageEncoder(cfg)
    assert cfg.depths == (2, 2, 8, 2) and cfg.dims == (80, 160, 320, 640)
    n = sum(p.numel() for p in enc.backbone.parameters())
    assert 14e6 < n < 16e6  # ConvNeXtV2-nano has 15.6 M parameters with its head; ~15 M without


def test_sparse_encoder_output_grid_and_cpu_backward():
    cfg = tiny()
    enc = SparseEncoder(16, cfg.voxel.grid_size, cfg.sparse)
    nx, ny, nz = cfg.voxel.grid_size
    g = torch.Generator().manual_seed(0)
    coords = torch.unique(torch.stack([torch.randint(0, n, (300,), generator=g) for n in (nz, ny, nx)], 1), dim=0)
    coords = torch.cat([torch.zeros(len(coords), 1, dtype=torch.long), coords], 1)
    feats = torch.randn(len(coords), 16, requires_grad=True)
    f, c, shape = enc(feats, coords, 1)
    ex, ey, ez = cfg.encoder_grid
    assert shape == (ez, ey, ex) and f.shape[1] == cfg.sparse.channels[-1]
    assert (c[:, 1] < ez).all() and (c[:, 2] < ey).all() and (c[:, 3] < ex).all()
    f.sum().backward()  # needs the spconv CPU patch
    assert feats.grad is not None and torch.isfinite(feats.grad).all()


def test_tokens_to_bev_pools_z_and_adds_duplicates():
    feats = torch.tensor([[1.0], [2.0], [4.0]])
    coords = torch.tensor([[0, 0, 1, 2], [0, 3, 1, 2], [0, 3, 1, 2]])  # b z y x
    bev = tokens_to_bev(feats, coords, 1, grid=(4, 3, 4), z_cells=2)
    assert bev.shape == (1, 2, 3, 4)
    assert bev[0, 0, 1, 2] == 1.0 and bev[0, 1, 1, 2] == 6.0 and bev.sum() == 7.0


def test_bev_backbone_output():
    cfg = wheelchair()
    bev = BEVBackbone(256, cfg.bev)
    nx, ny, _ = cfg.encoder_grid
    out = bev(torch.randn(1, 256, ny, nx))
    bx, by = cfg.bev_grid
    assert out.shape == (1, 384, by, bx) and (bx, by) == (24, 32)


def test_causal_conv_equals_conv1d():
    conv = torch.nn.Conv1d(6, 6, 4, groups=6, padding=3)
    x = torch.randn(2, 6, 11)
    torch.testing.assert_close(causal_depthwise_conv1d(x, conv.weight, conv.bias), conv(x)[..., :11])
    # reverse: the causal conv of the reversed sequence, read back in the original order
    flipped = conv(x.flip(-1))[..., :11].flip(-1)
    torch.testing.assert_close(causal_depthwise_conv1d(x, conv.weight, conv.bias, reverse=True), flipped)


def test_bimamba_backward_direction_equals_the_flipped_formulation():
    torch.manual_seed(0)
    m = BiMamba(16, 4, 4, 2, 4).eval()
    m.scan = selective_scan_ref
    x = torch.randn(2, 13, 16)
    with torch.no_grad():
        xz = m.in_proj(x).transpose(1, 2)
        xi, z = xz.chunk(2, dim=1)
        d = m.backward_ssm
        xf = F.silu(d.conv1d(xi.flip(-1))[..., :13])  # the backward direction written with explicit flips
        dbc = d.x_proj(xf.transpose(1, 2))
        dt, b, c = torch.split(dbc, [d.dt_rank, d.d_state, d.d_state], dim=-1)
        dt = (dt @ d.dt_proj.weight.T).transpose(1, 2)
        yb = selective_scan_ref(
            xf, dt, -torch.exp(d.A_log), b.transpose(1, 2), c.transpose(1, 2), d.D, z.flip(-1), d.dt_proj.bias, True
        ).flip(-1)
        expected = m.out_proj((m.forward_ssm(xi, z, selective_scan_ref) + yb).transpose(1, 2))
        torch.testing.assert_close(m(x), expected, rtol=1e-5, atol=1e-6)


def test_bimamba_directions_and_reference_scan():
    torch.manual_seed(0)
    m = BiMamba(16, 4, 4, 2, 4).eval()
    assert m.forward_ssm.A_log is not m.backward_ssm.A_log
    x = torch.randn(3, 20, 16)
    y = m(x)
    assert y.shape == x.shape
    m.scan = selective_scan_ref
    torch.testing.assert_close(m(x), y, rtol=1e-4, atol=1e-5)
    # the backward direction makes early outputs depend on late inputs
    x2 = x.clone()
    x2[:, -1] += 1.0
    assert (m(x2)[:, 0] - m(x)[:, 0]).abs().max() > 1e-6


def test_merge_and_diffusion():
    xyz = torch.tensor([[0, 0, 0], [1, 1, 1], [2, 0, 0], [5, 5, 1]])
    low, b, inv, g = merge_cells(xyz, torch.zeros(4, dtype=torch.long), (6, 6, 2), (2, 2, 2))
    assert g == (3, 3, 1) and len(low) == 3 and inv[0] == inv[1] != inv[2]
    feats = torch.tensor([[5.0], [0.1], [0.2], [0.3]])
    f2, x2, b2 = diffuse(feats, xyz, torch.zeros(4, dtype=torch.long), (6, 6, 2), ratio=0.25)
    new = x2[4:].tolist()
    assert sorted(new) == [[1, 1, 0]]  # only the in-grid, new diagonal neighbours of the top voxel (0, 0, 0)
    assert (f2[4:] == 0).all()


def test_mme_shapes_and_image_update():
    cfg = tiny()
    torch.manual_seed(0)
    mme = MultiModalMambaEncoder(cfg).eval()
    d = cfg.decoder.d_model
    ex, ey, ez = cfg.encoder_grid
    g = torch.Generator().manual_seed(1)
    xyz = torch.unique(torch.stack([torch.randint(2, n, (80,), generator=g) for n in (ex, ey, ez)], 1), dim=0)
    coords = torch.cat([torch.zeros(len(xyz), 1, dtype=torch.long), xyz[:, [2, 1, 0]]], 1)
    vox = torch.randn(len(coords), d)
    h, w = cfg.image.image_hw
    img16 = torch.randn(1, d, h // 16, w // 16)
    l2i = torch.tensor(default_camera(h, w).lidar2img, dtype=torch.float32)[None, None]
    v2, c2, i2 = mme(vox, coords, img16, l2i, 1)
    assert v2.shape[1] == d and len(v2) >= len(vox) and c2.shape == (len(v2), 4)
    assert i2.shape == img16.shape and torch.isfinite(i2).all()
    assert not torch.allclose(i2, img16)
    # variants: each branch alone
    for l2i_on, i2l_on in ((True, False), (False, True)):
        c = dataclasses.replace(cfg, mme=dataclasses.replace(cfg.mme, l2i=l2i_on, i2l=i2l_on))
        out = MultiModalMambaEncoder(c).eval()(vox, coords, img16, l2i, 1)
        assert np.isfinite(out[0].detach().numpy()).all()


def test_sparse_encoder_output_shape_matches_config_grid():
    for cfg in (tiny(), wheelchair()):
        enc = SparseEncoder(16, cfg.voxel.grid_size, cfg.sparse)
        ex, ey, ez = cfg.encoder_grid
        assert enc.output_shape() == (ez, ey, ex)
        f, c, shape = enc(torch.zeros(0, 16), torch.zeros(0, 4, dtype=torch.long), 1)
        assert f.shape == (0, cfg.sparse.channels[-1]) and shape == (ez, ey, ex)
