import pytest
import torch

from perception.ops.selective_scan import cpu_extension_available, selective_scan, selective_scan_cpu
from perception.ops.selective_scan_ref import selective_scan_ref


def _inputs(bt, d, length, n, dtype, seed=0, grad=False):
    g = torch.Generator().manual_seed(seed)

    def r(*shape, scale=1.0):
        return (torch.randn(*shape, generator=g, dtype=dtype) * scale).requires_grad_(grad)

    u = r(bt, d, length)
    delta = r(bt, d, length, scale=0.5)
    a = (-(torch.rand(d, n, generator=g, dtype=dtype) + 0.5)).requires_grad_(grad)
    b = r(bt, n, length)
    c = r(bt, n, length)
    dd = r(d)
    z = r(bt, d, length)
    bias = r(d, scale=0.1)
    return u, delta, a, b, c, dd, z, bias


@pytest.fixture(scope="module")
def ext():
    assert cpu_extension_available(), "the C++ selective scan must build on the test machines"


def test_reference_matches_closed_form_for_constant_inputs():
    # one channel, one state: h_t = a h_{t-1} + dt*b*u with a = exp(dt*A) -> geometric series
    length, dt, a_val = 6, 0.5, -0.4
    u = torch.ones(1, 1, length, dtype=torch.float64)
    delta = torch.full_like(u, dt)
    a = torch.tensor([[a_val]], dtype=torch.float64)
    b = torch.ones(1, 1, length, dtype=torch.float64)
    c = torch.ones(1, 1, length, dtype=torch.float64)
    y = selective_scan_ref(u, delta, a, b, c)
    decay = torch.exp(torch.tensor(dt * a_val, dtype=torch.float64))
    expected = torch.tensor([dt * sum(decay**k for k in range(t + 1)) for t in range(length)], dtype=torch.float64)
    torch.testing.assert_close(y[0, 0], expected)


@pytest.mark.parametrize("length", [1, 7, 64])
def test_cpu_kernel_equals_reference(ext, length):
    u, delta, a, b, c, dd, z, bias = _inputs(3, 16, length, 8, torch.float64)
    for kwargs in ({}, {"D": dd}, {"D": dd, "z": z, "delta_bias": bias, "delta_softplus": True}):
        y_ref = selective_scan_ref(u, delta, a, b, c, **kwargs)
        y_cpu = selective_scan_cpu(u, delta, a, b, c, **kwargs)
        torch.testing.assert_close(y_cpu, y_ref, rtol=1e-10, atol=1e-10)


def test_cpu_kernel_float32_close_to_float64_reference(ext):
    u, delta, a, b, c, dd, z, bias = _inputs(2, 32, 200, 16, torch.float64)
    y64 = selective_scan_ref(u, delta, a, b, c, dd, z, bias, True)
    args32 = [t.float() for t in (u, delta, a, b, c, dd, z, bias)]
    y32 = selective_scan_cpu(*args32[:5], D=args32[5], z=args32[6], delta_bias=args32[7], delta_softplus=True)
    assert y32.dtype == torch.float32
    torch.testing.assert_close(y32.double(), y64, rtol=1e-4, atol=1e-4)


def test_cpu_kernel_gradients_equal_reference(ext):
    args = _inputs(2, 8, 33, 4, torch.float64, grad=True)
    u, delta, a, b, c, dd, z, bias = args
    y_ref = selective_scan_ref(u, delta, a, b, c, dd, z, bias, True)
    y_cpu = selective_scan_cpu(u, delta, a, b, c, dd, z, bias, True)
    gy = torch.randn_like(y_ref)
    g_ref = torch.autograd.grad(y_ref, args, gy)
    g_cpu = torch.autograd.grad(y_cpu, args, gy)
    for name, gr, gc in zip("u delta A B C D z bias".split(), g_ref, g_cpu, strict=True):
        torch.testing.assert_close(gc, gr, rtol=1e-9, atol=1e-9, msg=f"gradient of {name}")


def test_cpu_kernel_gradcheck_float64(ext):
    u, delta, a, b, c, dd, z, bias = _inputs(1, 3, 5, 2, torch.float64, grad=True)
    assert torch.autograd.gradcheck(
        lambda *t: selective_scan_cpu(*t, delta_softplus=True), (u, delta, a, b, c, dd, z, bias), eps=1e-6
    )


def test_dispatch_uses_the_fast_kernel_on_cpu(ext):
    u, delta, a, b, c, *_ = _inputs(1, 4, 10, 2, torch.float32)
    y = selective_scan(u, delta, a, b, c)
    torch.testing.assert_close(y, selective_scan_cpu(u, delta, a, b, c))


def test_cpu_kernel_rejects_mismatched_shapes(ext):
    u, delta, a, b, c, *_ = _inputs(1, 4, 10, 2, torch.float32)
    with pytest.raises(RuntimeError, match="A must be"):
        selective_scan_cpu(u, delta, a[:3], b, c)


def test_reverse_scan_equals_flipped_scan(ext):
    args = _inputs(2, 8, 21, 4, torch.float64, grad=True)
    u, delta, a, b, c, dd, z, bias = args
    flipped = [t.flip(-1) for t in (u, delta, b, c, z)]
    y_flip = selective_scan_ref(flipped[0], flipped[1], a, flipped[2], flipped[3], dd, flipped[4], bias, True).flip(-1)
    y_ref = selective_scan_ref(u, delta, a, b, c, dd, z, bias, True, reverse=True)
    y_cpu = selective_scan_cpu(u, delta, a, b, c, dd, z, bias, True, reverse=True)
    torch.testing.assert_close(y_ref, y_flip)
    torch.testing.assert_close(y_cpu, y_flip, rtol=1e-10, atol=1e-10)
    gy = torch.randn_like(y_flip)
    for gf, gc in zip(torch.autograd.grad(y_flip, args, gy), torch.autograd.grad(y_cpu, args, gy), strict=True):
        torch.testing.assert_close(gc, gf, rtol=1e-9, atol=1e-9)
    assert torch.autograd.gradcheck(
        lambda *t: selective_scan_cpu(*t, delta_softplus=True, reverse=True),
        tuple(x[:1, :2, :6].detach().clone().requires_grad_() if x.ndim == 3 else x for x in (u, delta))
        + (
            a[:2].detach().clone().requires_grad_(),
            b[:1, :, :6].detach().clone().requires_grad_(),
            c[:1, :, :6].detach().clone().requires_grad_(),
        ),
    )
