"""The one place where spconv is adapted to CPU training.

spconv 2.3's sparse-conv autograd functions call ``spconv.pytorch.ops.get_current_stream()`` in their backward,
which calls ``torch.cuda.current_stream()`` unconditionally and fails on a CPU-only torch. On a CPU build the stream
handle is unused, so returning 0 is correct. The patch is applied by calling :func:`apply_spconv_cpu_patch` (the sparse
encoder does so when it is built); nothing happens at import. On a CUDA build the original function is kept.
"""

from __future__ import annotations

import torch

_PATCHED = False


def _null_stream() -> int:
    return 0


def apply_spconv_cpu_patch() -> bool:
    """Patch spconv's stream lookup when torch has no CUDA. Idempotent; returns whether the patch is active."""
    global _PATCHED
    if _PATCHED:
        return True
    if torch.cuda.is_available():
        return False
    import spconv.pytorch.ops as spconv_ops

    spconv_ops.get_current_stream = _null_stream
    _PATCHED = True
    return True
