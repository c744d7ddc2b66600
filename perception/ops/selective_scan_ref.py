"""Readable reference of Mamba's selective scan (the S6 recurrence), as in ``mamba_ssm.ops.selective_scan_interface``.

Shapes follow mamba: ``u, delta, z (B, D, L)``, ``A (D, N)``, ``B, C (B, N, L)`` (input-dependent),
``D, delta_bias (D,)``.

    h_t = exp(delta_t * A) * h_{t-1} + delta_t * B_t * u_t        # (B, D, N)
    y_t = <C_t, h_t> + D * u_t,     y = y * silu(z) when z is given

It is the ground truth the fast kernels are tested against; it is slow (a Python loop over L).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def selective_scan_ref(
    u: torch.Tensor,  # (B, D, L)
    delta: torch.Tensor,  # (B, D, L)
    A: torch.Tensor,  # (D, N)
    B: torch.Tensor,  # (B, N, L)
    C: torch.Tensor,  # (B, N, L)
    D: torch.Tensor | None = None,  # (D,)
    z: torch.Tensor | None = None,  # (B, D, L)
    delta_bias: torch.Tensor | None = None,  # (D,)
    delta_softplus: bool = False,
    reverse: bool = False,  # scan from the end: the same as flipping u, delta, B, C, z and the output
) -> torch.Tensor:  # (B, D, L)
    if reverse:
        flip = [None if t is None else t.flip(-1) for t in (u, delta, B, C, z)]
        y = selective_scan_ref(flip[0], flip[1], A, flip[2], flip[3], D, flip[4], delta_bias, delta_softplus)
        return y.flip(-1)
    dtype_in = u.dtype
    u, delta, A, B, C = (t.to(torch.promote_types(t.dtype, torch.float32)) for t in (u, delta, A, B, C))
    if delta_bias is not None:
        delta = delta + delta_bias[..., None].to(delta.dtype)
    if delta_softplus:
        delta = F.softplus(delta)
    batch, dim, length = u.shape
    delta_a = torch.exp(torch.einsum("bdl,dn->bdln", delta, A))  # (B, D, L, N)
    delta_b_u = torch.einsum("bdl,bnl,bdl->bdln", delta, B, u)  # (B, D, L, N)
    h = u.new_zeros(batch, dim, A.shape[1])  # (B, D, N)
    ys = []
    for t in range(length):
        h = delta_a[:, :, t] * h + delta_b_u[:, :, t]
        ys.append(torch.einsum("bdn,bn->bd", h, C[:, :, t]))
    y = torch.stack(ys, dim=2)  # (B, D, L)
    if D is not None:
        y = y + u * D[:, None].to(y.dtype)
    if z is not None:
        y = y * F.silu(z.to(y.dtype))
    return y.to(dtype_in)
