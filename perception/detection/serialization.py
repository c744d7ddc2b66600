"""Window serialisation and grouping of sparse tokens (paper, Eqs. 1-4).

X partition (priority x -> y -> z, z fastest), window [Wx, Wy, Wz]:

    window coordinate    w = floor(c / W)                                             (1)
    window index         I_win = (w_x * n_y + w_y) * n_z + w_z                          (2)
    index in window      I_in = (x mod Wx) * Wy * Wz + (y mod Wy) * Wz + (z mod Wz)     (3)
    sequence index       I = I_win * (Wx * Wy * Wz) + I_in                              (4)

The Y partition swaps x and y. Deviation: the paper writes Eq. (2) with the window sizes (Wy, Wz) as multipliers;
that is not unique once a grid has more windows per axis than the window has cells (two windows would share an index),
so ``n_y, n_z``, the numbers of windows per axis, are used. A shifted variant adds half a window to every coordinate.
Samples of a batch are kept apart by a batch offset above every index.
"""

from __future__ import annotations

from enum import Enum

import torch


class Partition(Enum):
    X = 0
    Y = 1


def serialization_index(
    xyz: torch.Tensor,  # (N, 3) long cell coordinates [x, y, z]
    batch: torch.Tensor,  # (N,) long sample index
    window: tuple[int, int, int],  # (Wx, Wy, Wz) cells
    grid: tuple[int, int, int],  # (X, Y, Z) cells
    partition: Partition,
    shift: bool = False,
) -> torch.Tensor:  # (N,) long
    w = list(window)
    g = list(grid)
    c = xyz
    if shift:
        half = xyz.new_tensor([v // 2 for v in w])
        c = c + half
        g = [gi + wi // 2 for gi, wi in zip(g, w, strict=True)]
    if partition is Partition.Y:
        c = c[:, [1, 0, 2]]
        w = [w[1], w[0], w[2]]
        g = [g[1], g[0], g[2]]
    n = [-(-gi // wi) for gi, wi in zip(g, w, strict=True)]  # windows per axis
    win = c // c.new_tensor(w)  # (1)
    inw = c % c.new_tensor(w)
    i_win = (win[:, 0] * n[1] + win[:, 1]) * n[2] + win[:, 2]  # (2)
    i_in = (inw[:, 0] * w[1] + inw[:, 1]) * w[2] + inw[:, 2]  # (3)
    volume = w[0] * w[1] * w[2]
    index = i_win * volume + i_in  # (4)
    return batch * (n[0] * n[1] * n[2] * volume) + index


def group_indices(
    seq_index: torch.Tensor,  # (N,) long, batch offset included
    batch: torch.Tensor,  # (N,) long
    batch_size: int,
    group_size: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sort tokens by ``seq_index`` and cut each sample's sequence into groups of ``group_size``.

    A sample's sequence is padded to a multiple of the group size by repeating its tokens from its start (groups never
    mix samples). Returns ``gather`` (K * group_size,) token indices and ``primary`` (K * group_size,) bool, true at
    exactly one position per token (where its output is read back).
    """
    order = torch.argsort(seq_index, stable=True)
    counts = torch.bincount(batch, minlength=batch_size).tolist()
    gathers, primaries, start = [], [], 0
    for n in counts:
        if n == 0:
            continue
        padded = -(-n // group_size) * group_size
        pos = torch.arange(padded, device=seq_index.device)
        gathers.append(order[start + pos % n])
        primaries.append(pos < n)
        start += n
    if not gathers:
        empty = seq_index.new_zeros(0)
        return empty, empty.bool()
    return torch.cat(gathers), torch.cat(primaries)
