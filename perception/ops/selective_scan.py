"""Selective scan with a fused CPU kernel and mamba_ssm's CUDA kernel, chosen per device.

- :func:`selective_scan_ref` (``selective_scan_ref.py``): the readable reference, ground truth of the tests.
- :func:`selective_scan_cpu`: ``selective_scan_cpu.cpp`` built once with ``torch.utils.cpp_extension.load_inline``
  (about 25 s cold, cached under ``~/.cache/simval/torch_extensions``; never inside the repository) with a hand-written
  backward. Measured on a 2-core CPU it is the fastest CPU variant (see docs in ``../shared/reference``: ~10x the torch
  chunked scan); the autograd backward of the reference is unusable for training (~25 s at 6x512).
- ``mamba_ssm``'s fused CUDA kernel on CUDA tensors when the package is importable.

:func:`selective_scan` dispatches: CUDA + mamba_ssm -> CUDA kernel; CPU + a compiler -> fused C++; otherwise the
reference (with a one-time warning). The D skip, the softplus/bias of delta and the z gate stay in torch around the
fused core, so autograd handles them.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import warnings
from pathlib import Path

import torch
import torch.nn.functional as F

from perception.ops.selective_scan_ref import selective_scan_ref

_SOURCE = Path(__file__).with_name("selective_scan_cpu.cpp")
_CFLAGS = ("-O3", "-ffast-math", "-fopenmp", "-march=native")  # native: vectorised expf (~2x, measured)


def extension_cache_dir() -> Path:
    """Where compiled extensions live: $SIMVAL_CACHE or $XDG_CACHE_HOME/simval or ~/.cache/simval."""
    root = os.environ.get("SIMVAL_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "simval"
    )
    return Path(root) / "torch_extensions"


def _cpu_signature() -> str:
    """The CPU's model and feature flags: a build made with -march=native is only reused on the same kind of CPU."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor()
    keep = [ln for ln in lines if ln.startswith(("model name", "flags"))][:2]
    return "|".join(keep)


@functools.cache
def load_cpu_extension():
    """Build (first call, ~25 s) or load the cached C++ scan. Raises RuntimeError when it cannot be built."""
    from torch.utils.cpp_extension import load_inline

    source = _SOURCE.read_text()
    key = hashlib.sha256(
        "|".join(
            [
                source,
                " ".join(_CFLAGS),
                torch.__version__,
                platform.machine(),
                platform.python_version(),
                _cpu_signature(),
            ]
        ).encode()
    ).hexdigest()[:16]
    build_dir = extension_cache_dir() / f"selective_scan_cpu_{key}"
    build_dir.mkdir(parents=True, exist_ok=True)
    try:
        return load_inline(
            name=f"simval_selective_scan_{key}",
            cpp_sources=[source],
            functions=["scan_fwd", "scan_bwd"],
            extra_cflags=list(_CFLAGS),
            extra_ldflags=["-fopenmp"],
            build_directory=str(build_dir),
            verbose=False,
        )
    except Exception as exc:  # compiler missing or failing: reported to the caller, who falls back
        raise RuntimeError(f"could not build the C++ selective scan in {build_dir}: {exc}") from exc


@functools.cache
def cpu_extension_available() -> bool:
    try:
        load_cpu_extension()
        return True
    except RuntimeError as exc:
        warnings.warn(f"{exc}; using the slow reference selective scan", RuntimeWarning, stacklevel=2)
        return False


@functools.cache
def _mamba_cuda_fn():
    try:
        from mamba_ssm.ops.selective_scan_interface import selective_scan_fn
    except Exception:
        return None
    return selective_scan_fn


class _ScanCoreCPU(torch.autograd.Function):
    """y = scan(u, delta, A, B, C) without skip or gate; B, C given time-major (Bt, L, N)."""

    @staticmethod
    def forward(ctx, u, delta, A, Bt, Ct, reverse: bool):
        ext = load_cpu_extension()
        ctx.save_for_backward(u, delta, A, Bt, Ct)
        ctx.reverse = reverse
        return ext.scan_fwd(u, delta, A, Bt, Ct, reverse)

    @staticmethod
    def backward(ctx, gy):
        ext = load_cpu_extension()
        u, delta, A, Bt, Ct = ctx.saved_tensors
        return (*ext.scan_bwd(u, delta, A, Bt, Ct, gy, ctx.reverse), None)


def _prepare_delta(delta, delta_bias, delta_softplus):
    if delta_bias is not None:
        delta = delta + delta_bias[..., None].to(delta.dtype)
    if delta_softplus:
        delta = F.softplus(delta)
    return delta


def selective_scan_cpu(
    u: torch.Tensor,  # (B, D, L)
    delta: torch.Tensor,  # (B, D, L)
    A: torch.Tensor,  # (D, N)
    B: torch.Tensor,  # (B, N, L)
    C: torch.Tensor,  # (B, N, L)
    D: torch.Tensor | None = None,  # (D,)
    z: torch.Tensor | None = None,  # (B, D, L)
    delta_bias: torch.Tensor | None = None,  # (D,)
    delta_softplus: bool = False,
    reverse: bool = False,
) -> torch.Tensor:  # (B, D, L)
    """The fused C++ scan; same signature and result as :func:`selective_scan_ref`."""
    dtype_in = u.dtype
    work = torch.float64 if u.dtype == torch.float64 else torch.float32
    delta = _prepare_delta(delta.to(work), delta_bias, delta_softplus)
    u_w = u.to(work).contiguous()
    y = _ScanCoreCPU.apply(
        u_w,
        delta.contiguous(),
        A.to(work).contiguous(),
        B.to(work).transpose(1, 2).contiguous(),  # (B, L, N)
        C.to(work).transpose(1, 2).contiguous(),  # (B, L, N)
        reverse,
    )
    if D is not None:
        y = y + u_w * D[:, None].to(work)
    if z is not None:
        y = y * F.silu(z.to(work))
    return y.to(dtype_in)


def selective_scan(
    u: torch.Tensor,
    delta: torch.Tensor,
    A: torch.Tensor,
    B: torch.Tensor,
    C: torch.Tensor,
    D: torch.Tensor | None = None,
    z: torch.Tensor | None = None,
    delta_bias: torch.Tensor | None = None,
    delta_softplus: bool = False,
    reverse: bool = False,
) -> torch.Tensor:
    """Dispatch to the fastest available implementation for ``u``'s device (see the module docstring).

    ``reverse`` scans from the end of the sequence (equal to flipping every sequence input and the output).
    """
    if u.is_cuda:
        fn = _mamba_cuda_fn()
        if fn is None:
            return selective_scan_ref(u, delta, A, B, C, D, z, delta_bias, delta_softplus, reverse)
        if not reverse:
            return fn(u, delta, A, B, C, D, z, delta_bias, delta_softplus)
        flip = [None if t is None else t.flip(-1) for t in (u, delta, B, C, z)]
        y = fn(flip[0], flip[1], A, flip[2], flip[3], D, flip[4], delta_bias, delta_softplus)
        return y.flip(-1)
    if cpu_extension_available():
        return selective_scan_cpu(u, delta, A, B, C, D, z, delta_bias, delta_softplus, reverse)
    return selective_scan_ref(u, delta, A, B, C, D, z, delta_bias, delta_softplus, reverse)
