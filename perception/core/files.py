"""Reading weight files: one clear error naming the file for a missing, empty, truncated or foreign file."""

from __future__ import annotations

from pathlib import Path


def load_torch_file(path: Path, what: str, map_location="cpu"):
    """``torch.load(path, weights_only=True)``; ``FileNotFoundError`` / ``ValueError`` naming the file (``what`` says
    what was expected) instead of torch's tracebacks."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: empty file, not {what}")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # truncated zip, garbage, a pickle of something else
        raise ValueError(f"{path}: not a readable torch file ({type(exc).__name__}: {exc})") from None
