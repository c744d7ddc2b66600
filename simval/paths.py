"""Locations of the repository's assets and of the shared third-party data."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
SCENES_DIR = REPO_ROOT / "scenes"
SCENARIOS_DIR = SCENES_DIR / "scenarios"
WEIGHTS_DIR = REPO_ROOT / "weights"


def shared_data_dir() -> Path:
    """``../shared/data`` relative to the repository root (override with SIMVAL_SHARED_DATA)."""
    return Path(os.environ.get("SIMVAL_SHARED_DATA", REPO_ROOT.parent / "shared" / "data"))
