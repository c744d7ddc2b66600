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


def git_commit() -> str:
    """The repository's commit (with ``+modified`` when the working tree differs), or 'unknown' outside git."""
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=10)
        if head.returncode:
            return "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=10,
        )
        return head.stdout.strip() + ("+modified" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
