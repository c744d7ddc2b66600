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


# Torch threads in every test: 1 by default (the machine is shared; performance lives in the benchmarks). CI runs the
# numerics-sensitive tests a second time with SIMVAL_TEST_THREADS=2 and ATEN_CPU_CAPABILITY=default (.ci/run), so a
# result that depends on the thread count or the vector ISA fails there.
TEST_THREADS = int(os.environ.get("SIMVAL_TEST_THREADS", "1"))

# Test folders whose results depend on floating-point reductions (kernels, models, tracker, IoU): marked `numerics`.
NUMERICS_DIRS = ("core", "detection", "prediction", "tracking")


def pytest_collection_modifyitems(config, items):
    root = Path(__file__).parent
    for item in items:
        rel = Path(str(item.fspath)).relative_to(root)
        if rel.parts and rel.parts[0] in NUMERICS_DIRS:
            item.add_marker(pytest.mark.numerics)


@pytest.fixture(autouse=True)
def _test_threads():
    threads = torch.get_num_threads()
    torch.set_num_threads(TEST_THREADS)
    yield
    torch.set_num_threads(threads)
