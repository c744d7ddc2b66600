import numpy as np
import pytest
import torch

from perception.core.iou import (
    bev_corners_torch,
    bev_intersection_pairs,
    quad_intersection_area,
    reference_bev_intersection,
)


def test_sort_free_quad_intersection_equals_polygon_kernel_and_clipping_reference():
    rng = np.random.default_rng(0)
    n = 3000
    a = np.zeros((n, 7))
    a[:, :2] = rng.uniform(-2, 2, (n, 2))
    a[:, 3:6] = rng.uniform(0.3, 3, (n, 3))
    a[:, 6] = rng.uniform(-np.pi, np.pi, n)
    b = a.copy()
    b[:, :2] += rng.normal(0, 1, (n, 2))
    b[:, 3:5] = rng.uniform(0.3, 3, (n, 2))
    b[:, 6] = rng.uniform(-np.pi, np.pi, n)
    b[:100] = a[:100]  # identical boxes
    b[100:200, 6] = a[100:200, 6] + np.pi  # the same box turned by pi
    b[200:300] = a[200:300]
    b[200:300, 3:5] *= 0.5  # nested
    ca, cb = bev_corners_torch(torch.as_tensor(a)), bev_corners_torch(torch.as_tensor(b))
    fast = quad_intersection_area(ca, cb)
    torch.testing.assert_close(fast, bev_intersection_pairs(a, b), atol=1e-9, rtol=0)
    for k in range(0, n, 97):
        assert fast[k].item() == pytest.approx(reference_bev_intersection(a[k], b[k]), abs=1e-9)
    np.testing.assert_allclose(fast[:100].numpy(), a[:100, 3] * a[:100, 4], atol=1e-12)


def test_shared_edges_and_touching_boxes():
    # unit squares of side 2: overlapping by half, touching end to end, identical after a quarter turn, corner-touching
    s = np.array(
        [
            [0, 0, 0, 2, 2, 1, 0],
            [1, 0, 0, 2, 2, 1, 0],
            [2, 0, 0, 2, 2, 1, 0],
            [0, 0, 0, 2, 2, 1, np.pi / 2],
            [0, 1, 0, 2, 2, 1, 0],
            [0.5, 0.5, 0, 1, 1, 1, 0],
            [2, 2, 0, 2, 2, 1, 0],
        ],
        dtype=float,
    )
    c = bev_corners_torch(torch.as_tensor(s))
    for i in range(len(s)):
        for j in range(len(s)):
            got = quad_intersection_area(c[i : i + 1], c[j : j + 1]).item()
            assert got == pytest.approx(reference_bev_intersection(s[i], s[j]), abs=1e-12), (i, j)
