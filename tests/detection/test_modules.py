import dataclasses

import numpy as np
import pytest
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


# --- MME: which inputs reach which outputs (gradient reachability) --------------------------------------------------
#
# A Mamba scan mixes every token of a group (both directions), so the exact statement the MME supports is "an output
# depends on an input only if some chain of groups connects them". Each MM-Block serialises its tokens by window
# (``serialization.py``), sorts them and cuts the sorted sequence into consecutive groups of ``group`` tokens; a
# sample's sequence is padded by repeating its *first* tokens into its last group. The probes below are built so that
# every group is exactly one window (each window holds exactly ``group`` tokens, and the X and Y partitions visit the
# windows in the same order): then a group boundary is a window boundary and "far" (another window) means exactly zero
# gradient, while everything inside the window is reached.


def _shifted_camera(h: int, w: int, cx_shift: float) -> np.ndarray:
    """(4, 4) lidar2img of the default forward camera with its principal point moved by ``cx_shift`` pixels."""
    cam = default_camera(h, w)
    cam.intrinsics = cam.intrinsics.copy()
    cam.intrinsics[0, 2] += cx_shift
    return cam.lidar2img


def _voxel_patches(cfg, cells, mats) -> list[list[tuple[int, int, int]]]:
    """Per voxel cell, the (camera, u, v) stride-16 patches its centre projects into, computed here with numpy."""
    r = np.asarray(cfg.voxel.point_range)
    grid = np.asarray(cfg.encoder_grid)
    h, w = cfg.image.image_hw
    centres = r[:3] + (np.asarray(cells) + 0.5) * (r[3:] - r[:3]) / grid
    out = []
    for c in centres:
        seen = []
        for j, m in enumerate(mats):
            x, y, z = (m @ np.append(c, 1.0))[:3]
            if z > 0 and 0 <= x / z < w and 0 <= y / z < h:
                seen.append((j, int(x / z // 16), int(y / z // 16)))
        out.append(seen)
    return out


def _coords(cells) -> torch.Tensor:
    xyz = torch.tensor(cells)
    return torch.cat([torch.zeros(len(xyz), 1, dtype=torch.long), xyz[:, [2, 1, 0]]], 1)  # b z y x


# Two cameras (tiny, 64 x 96 -> 4 x 6 patches each); camera 1 is camera 0 with the principal point 48 px (3 patches)
# to the left, i.e. it sees what lies 48 px to the right of camera 0's image. L2I tokens live on the (12, 4, 1) grid
# (camera j's patch (u, v) at x = 6 j + u). Three window shapes cut it into bands of 3 columns, single columns, or
# rows; each probe's voxels are chosen (encoder cells [x, y, z]) so that every window receives the same number of voxel
# tokens (a voxel seen by both cameras gives two tokens).
L2I_PROBES = {
    "bands": (  # window (3, 4, 1): 12 patches + 4 voxel tokens per band
        (3, 4, 1),
        16,
        [(3, 8, 0), (7, 10, 0), (8, 11, 1), (12, 9, 1)]  # camera 0, u < 48 px
        + [(8, 7, 1), (10, 3, 0), (13, 4, 1), (15, 4, 2)]  # both cameras: camera 0 48-96 px, camera 1 0-48 px
        + [(5, 4, 1), (7, 2, 1), (9, 0, 1), (12, 0, 1)],  # camera 1 only, 48-96 px
    ),
    "columns": (  # window (1, 4, 1): 4 patches + 1 voxel token per column
        (1, 4, 1),
        5,
        [(3, 9, 1), (5, 9, 1), (6, 8, 0), (5, 7, 1), (2, 7, 1), (3, 6, 0), (7, 3, 0), (5, 3, 1), (3, 4, 0)],
    ),
    "rows": (  # window (12, 1, 1): 12 patches + 2 voxel tokens per row
        (12, 1, 1),
        14,
        [(7, 6, 2), (5, 9, 1), (5, 3, 1), (6, 7, 0), (3, 9, 0), (3, 4, 0)],
    ),
}


@pytest.mark.parametrize("probe", sorted(L2I_PROBES))
def test_mme_l2i_voxel_reaches_the_patches_it_projects_into_and_no_far_patch(probe):
    """LiDAR-to-Image only (I2L off), two cameras. For every output patch, backpropagate from it and read which input
    voxels get a gradient: exactly the voxels with a token in that patch's window, i.e. those projecting into the
    window (band / column / row depending on the probe), with a clearly non-zero gradient from the very patch each
    voxel projects into; every voxel projecting elsewhere gets exactly zero. The column and row probes together pin
    each voxel's influence to its own patch's column and row.

    Catches voxel tokens placed at the wrong 2D position: u / v swapped or flipped, an off-by-one patch, the camera
    offset ``j * W16`` missing (camera 1's tokens would land in camera 0's columns), cameras swapped, voxel features
    paired with another voxel's projection, and voxel tokens never joined to the patch tokens.
    """
    window, group, cells = L2I_PROBES[probe]
    cfg = tiny(num_cameras=2)
    cfg = dataclasses.replace(cfg, mme=dataclasses.replace(cfg.mme, i2l=False, l2i_window=window, l2i_group=group))
    h, w = cfg.image.image_hw
    h16, w16 = h // 16, w // 16
    mats = [_shifted_camera(h, w, 0.0), _shifted_camera(h, w, -48.0)]
    seen = _voxel_patches(cfg, cells, mats)

    def window_of(j, u, v):
        return (j * w16 + u) // window[0], v // window[1]

    # premise: every window holds exactly `group` tokens, so that groups coincide with windows
    windows = [window_of(j, u, v) for j in range(2) for u in range(w16) for v in range(h16)]
    windows += [window_of(*p) for s in seen for p in s]
    assert set(windows.count(x) for x in set(windows)) == {group}, "probe construction: windows must be full groups"

    torch.manual_seed(0)
    mme = MultiModalMambaEncoder(cfg).eval()
    d = cfg.decoder.d_model
    g = torch.Generator().manual_seed(1)
    vox = torch.randn(len(cells), d, generator=g, requires_grad=True)
    img16 = torch.randn(2, d, h16, w16, generator=g)
    l2i = torch.tensor(np.array(mats), dtype=torch.float32)[None]
    _, _, out = mme(vox, _coords(cells), img16, l2i, 1)
    r = torch.randn(d, generator=g)
    for j in range(2):
        for u in range(w16):
            for v in range(h16):
                (grad,) = torch.autograd.grad((out[j, :, v, u] * r).sum(), vox, retain_graph=True)
                norm = grad.norm(dim=1)
                for k, s in enumerate(seen):
                    if (j, u, v) in s:
                        assert norm[k] > 1e-2, (probe, cells[k], (j, u, v), "own patch")
                    elif window_of(j, u, v) in {window_of(*p) for p in s}:
                        assert norm[k] > 0, (probe, cells[k], (j, u, v), "same window")
                    else:
                        assert norm[k] == 0, (probe, cells[k], (j, u, v), "far patch")


# Image-to-LiDAR probe on the tiny encoder grid (16, 16, 3) of 0.6 x 0.6 x 1 m cells, I2L windows (5, 5, 2), groups of
# 32, one forward camera (4 x 6 patches). FAR: 32 voxels filling x 0-3, y 0-3, z 0-1, inside window (0, 0, 0)
# (x < 5, y < 5, z < 2); no cell of that window projects into the image, so no patch token can join it and it is
# exactly the first group in both partitions (the padding repeats *its* tokens into the last group, which couples it
# to the others in the other direction only). WALL: x = 7 (4.5 m), y 5-9, z 0-2, in front of the image's right part.
# BOX: x 6-8, y 11-13, z 0-2, in front of its left column. With the patch tokens assigned by ``i2l_assign`` the wall's
# windows hold 32 tokens, so the box (sorted after the wall in both partitions) starts a new group.
I2L_FAR = [(x, y, z) for x in range(4) for y in range(4) for z in range(2)]
I2L_WALL = [(7, y, z) for y in range(5, 10) for z in range(3)]
I2L_BOX = [(x, y, z) for x in (6, 7, 8) for y in (11, 12, 13) for z in range(3)]


def _i2l_setup(cfg):
    cells = I2L_FAR + I2L_WALL + I2L_BOX
    h, w = cfg.image.image_hw
    torch.manual_seed(0)
    mme = MultiModalMambaEncoder(cfg).eval()
    d = cfg.decoder.d_model
    g = torch.Generator().manual_seed(1)
    vox = torch.randn(len(cells), d, generator=g)
    img16 = torch.randn(1, d, h // 16, w // 16, generator=g, requires_grad=True)
    l2i = torch.tensor(default_camera(h, w).lidar2img, dtype=torch.float32)[None, None]
    return cells, mme, vox, img16, l2i, torch.randn(d, generator=g)


def _grads_from_voxels(mme, cells, vox, img16, l2i, r, which):
    """(len(which), H16, W16) norm of d(voxel k's output . r) / d(input patch), one backward pass per voxel."""
    v2, _, _ = mme(vox, _coords(cells), img16, l2i, 1)
    out = []
    for k in which:
        (grad,) = torch.autograd.grad((v2[k] * r).sum(), img16, retain_graph=True)
        out.append(grad[0].norm(dim=0))
    return torch.stack(out)


def test_mme_i2l_patch_reaches_voxels_near_its_ray_and_not_far_ones():
    """Image-to-LiDAR only, one MM-Layer at full resolution (the wheelchair_cpu layout: no down level, no final layers;
    diffusion off so the token set is fixed). Backpropagating from each voxel's output: patch (u=4, v=1), whose ray
    meets the wall at cell (7, 6, 1), reaches that wall voxel and the rest of the wall but no box voxel and no far
    voxel; patch (u=0, v=1), whose ray passes through the box, reaches the box voxels near it but no wall voxel; no
    patch reaches any far voxel.

    Scope: a patch's token also reads its 3 x 3 patch neighbourhood (``patch_conv``) and mixes with its whole group, so
    "near" means "in the group of the cell its token is assigned to"; both probe patches have neighbourhoods assigned
    only to their own cluster. Catches patch tokens placed at the wrong 3D cell (coordinates permuted, another
    candidate's cell, another patch's features), patch tokens that never join the voxel sequence, and leaks of image
    features to voxels outside the patch's group.
    """
    cfg = tiny()
    mme_cfg = dataclasses.replace(cfg.mme, l2i=False, i2l_down_scales=(), final_layers=0, diffusion_ratio=0.0)
    cfg = dataclasses.replace(cfg, mme=mme_cfg)
    cells, mme, vox, img16, l2i, r = _i2l_setup(cfg)
    # premise: the far window is out of view, the wall's side of the sequence is exactly one group
    far_window = [(x, y, z) for x in range(5) for y in range(5) for z in range(2)]
    assert all(not s for s in _voxel_patches(cfg, far_window, [l2i[0, 0].double().numpy()])), "far window in view"
    _, t_xyz, _, _ = mme.image_tokens(torch.tensor(cells), torch.zeros(len(cells), dtype=torch.long), img16, l2i, 1)
    wall_side = [c for c in cells + t_xyz.tolist() if c[0] // 5 == 1 and c[1] // 5 <= 1]
    box_side = [c for c in cells + t_xyz.tolist() if c[0] // 5 >= 1 and c[1] // 5 >= 2]
    n_all = len(cells) + len(t_xyz)
    assert len(wall_side) == 32 and len(I2L_FAR) + len(wall_side) + len(box_side) == n_all, (
        "probe construction: the wall's side must be one full group, every token on the wall's or the box's side"
    )

    g = _grads_from_voxels(mme, cells, vox, img16, l2i, r, range(len(cells)))  # (N, 4, 6)
    far, wall, box = (
        g[: len(I2L_FAR)],
        g[len(I2L_FAR) : len(I2L_FAR) + len(I2L_WALL)],
        g[len(I2L_FAR) + len(I2L_WALL) :],
    )
    assert (far == 0).all()  # no patch reaches the far voxels
    assert g[cells.index((7, 6, 1)), 1, 4] > 1e-2  # the wall voxel on the ray of patch (4, 1)
    assert (wall[:, 1, 4] > 0).all() and (box[:, 1, 4] == 0).all()
    assert (box[:, 1, 0] > 0).all() and (wall[:, 1, 0] == 0).all()
    assert g[cells.index((7, 12, 1)), 1, 0] > 1e-2  # a box voxel on the ray of patch (0, 1)


def test_mme_i2l_full_tiny_patch_reaches_the_voxel_on_its_ray():
    """Image-to-LiDAR only with the full tiny layout (one down level, merge / expand, a shifted final layer, diffusion):
    patch (u=4, v=1) reaches the wall voxel its ray meets, (7, 6, 1), with a clearly non-zero gradient.

    Only the near half is asserted here: at the coarse level (8 x 8 x 2 cells, groups of 32 coarse tokens, about a
    quarter of the tiny grid) the far voxels share a group with wall tokens, so in this layout every patch does reach
    them; the exact "not far" statement is made in the single-level test above. Catches patch tokens dropped or placed
    away from their ray in the full block.
    """
    cfg = tiny()
    cfg = dataclasses.replace(cfg, mme=dataclasses.replace(cfg.mme, l2i=False))
    cells, mme, vox, img16, l2i, r = _i2l_setup(cfg)
    g = _grads_from_voxels(mme, cells, vox, img16, l2i, r, [cells.index((7, 6, 1))])
    assert g[0, 1, 4] > 1e-2
