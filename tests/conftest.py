import os
from pathlib import Path

import pytest
import torch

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


@pytest.fixture(autouse=True)
def _one_thread():
    """Tests run single-threaded (the machine is shared); performance lives in the benchmarks (`simval bench`)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
