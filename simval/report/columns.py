"""Per-frame rows of a long run kept compact: ``FrameColumns`` appends one frame's arrays and keeps them as a few
concatenated blocks (a list of small per-frame arrays would cost an array header, ~100 bytes, each)."""

from __future__ import annotations

import numpy as np

BLOCK_FRAMES = 256  # frames appended before their rows are concatenated into one block per column


class FrameColumns:
    """Named columns, each a ragged array over frames: ``append(a=..., b=...)`` adds one frame's rows of every
    column (its own count each), ``frame(i)`` reads frame ``i`` back, ``column(name)`` the whole column."""

    def __init__(self, dtypes: dict[str, np.dtype | type]):
        self.dtypes = {k: np.dtype(v) for k, v in dtypes.items()}
        self._blocks: dict[str, list[np.ndarray]] = {k: [] for k in self.dtypes}
        self._pending: dict[str, list[np.ndarray]] = {k: [] for k in self.dtypes}
        self._count_blocks: list[np.ndarray] = []  # (frames, columns) int64 rows per frame and column
        self._pending_counts: list[tuple[int, ...]] = []
        self._starts: np.ndarray | None = None  # (F + 1, columns) offsets, built on the first read

    def __len__(self) -> int:
        return sum(len(b) for b in self._count_blocks) + len(self._pending_counts)

    def append(self, **rows) -> None:
        if rows.keys() != self.dtypes.keys():
            raise ValueError(f"FrameColumns.append: columns {sorted(rows)} given, {sorted(self.dtypes)} expected")
        for name, v in rows.items():
            self._pending[name].append(np.asarray(v, self.dtypes[name]))
        self._pending_counts.append(tuple(len(rows[name]) for name in self.dtypes))
        self._starts = None
        if len(self._pending_counts) >= BLOCK_FRAMES:
            self._consolidate()

    def _consolidate(self) -> None:
        if not self._pending_counts:
            return
        for name, parts in self._pending.items():
            self._blocks[name].append(np.concatenate(parts))
            self._pending[name] = []
        self._count_blocks.append(np.array(self._pending_counts, np.int64).reshape(-1, len(self.dtypes)))
        self._pending_counts = []

    def column(self, name: str) -> np.ndarray:
        """Every frame's rows of column ``name``, in frame order."""
        self._consolidate()
        blocks = self._blocks[name]
        if len(blocks) > 1:
            self._blocks[name] = blocks = [np.concatenate(blocks)]
        return blocks[0] if blocks else np.zeros(0, self.dtypes[name])

    def frame(self, i: int) -> dict[str, np.ndarray]:
        """The rows of frame ``i`` of every column (views into the blocks)."""
        if self._starts is None:
            self._consolidate()
            counts = np.concatenate(self._count_blocks) if self._count_blocks else np.zeros((0, len(self.dtypes)))
            self._starts = np.vstack([np.zeros((1, len(self.dtypes)), np.int64), np.cumsum(counts, axis=0)])
        s = self._starts
        return {name: self.column(name)[s[i, c] : s[i + 1, c]] for c, name in enumerate(self.dtypes)}
