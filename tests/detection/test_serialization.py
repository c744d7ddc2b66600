import torch

from perception.detection.serialization import Partition, group_indices, serialization_index


def test_x_partition_index_equations_on_hand_made_coordinates():
    # grid 8 x 6 x 4, window 4 x 3 x 2 -> windows per axis (2, 2, 2), window volume 24
    xyz = torch.tensor([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [5, 4, 3], [4, 0, 0]])
    idx = serialization_index(xyz, torch.zeros(6, dtype=torch.long), (4, 3, 2), (8, 6, 4), Partition.X)
    # point (5, 4, 3): window (1, 1, 1) -> I_win = (1*2 + 1)*2 + 1 = 7; in-window (1, 1, 1) -> 1*3*2 + 1*2 + 1 = 9
    assert idx.tolist() == [0, 6, 2, 1, 7 * 24 + 9, 4 * 24 + 0]


def test_y_partition_swaps_x_and_y():
    xyz = torch.tensor([[1, 0, 0], [0, 1, 0]])
    b = torch.zeros(2, dtype=torch.long)
    ix = serialization_index(xyz, b, (4, 4, 2), (8, 8, 2), Partition.X)
    iy = serialization_index(xyz, b, (4, 4, 2), (8, 8, 2), Partition.Y)
    assert ix[0] > ix[1]  # x has priority: (1, 0) after (0, 1)
    assert iy[0] < iy[1]  # y has priority
    swapped = serialization_index(xyz[:, [1, 0, 2]], b, (4, 4, 2), (8, 8, 2), Partition.X)
    assert iy.tolist() == swapped.tolist()


def test_indices_are_unique_and_window_contiguous():
    g = torch.Generator().manual_seed(0)
    grid = (30, 20, 6)
    all_cells = torch.stack(torch.meshgrid(*[torch.arange(n) for n in grid], indexing="ij"), -1).reshape(-1, 3)
    keep = torch.randperm(len(all_cells), generator=g)[:500]
    xyz = all_cells[keep]
    for part in Partition:
        for shift in (False, True):
            idx = serialization_index(xyz, torch.zeros(len(xyz), dtype=torch.long), (7, 5, 4), grid, part, shift)
            assert len(torch.unique(idx)) == len(idx)
            # sorted by index, the window coordinates never return to an earlier window
            w = torch.tensor([7, 5, 4]) if part is Partition.X else torch.tensor([5, 7, 4])
            c = xyz if part is Partition.X else xyz[:, [1, 0, 2]]
            c = c + (w // 2 if shift else 0) * (1 if part is Partition.X else 1)
            win = c[torch.argsort(idx)] // w
            changes = (win[1:] != win[:-1]).any(1).sum()
            assert changes + 1 == len(torch.unique(win, dim=0))


def test_batches_never_interleave():
    xyz = torch.tensor([[5, 5, 1], [0, 0, 0], [1, 1, 0]])
    batch = torch.tensor([0, 1, 1])
    idx = serialization_index(xyz, batch, (4, 4, 2), (8, 8, 2), Partition.X)
    assert idx[0] < idx[1] and idx[0] < idx[2]


def test_grouping_pads_by_repeating_and_reads_each_token_once():
    seq = torch.tensor([5, 3, 9, 1, 7, 2, 8])
    batch = torch.tensor([0, 0, 0, 0, 1, 1, 1])
    seq = seq + batch * 100
    gather, primary = group_indices(seq, batch, 2, group_size=3)
    assert len(gather) == 6 + 3  # sample 0: 4 tokens -> 6; sample 1: 3 tokens -> 3
    assert sorted(gather[primary].tolist()) == list(range(7))
    assert gather[:6].tolist() == [3, 1, 0, 2, 3, 1]  # sorted 1 3 5 9, then repeats from the start
    assert set(gather[6:].tolist()) == {4, 5, 6}
