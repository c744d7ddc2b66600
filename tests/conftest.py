import os
from pathlib import Path

import pytest

from simval.paths import shared_data_dir

IN_CI = os.environ.get("CI", "").lower() == "true"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The shared third-party data folder. In CI it must exist (the test fails); elsewhere a missing folder skips."""
    root = shared_data_dir()
    if not root.is_dir():
        if IN_CI:
            pytest.fail(f"shared data folder {root} is missing in CI")
        pytest.skip(f"shared data folder {root} not found (clone it beside the repo as ../shared/data)")
    return root
