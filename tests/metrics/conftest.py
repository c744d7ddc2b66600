import pytest
import torch


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Scoring tests run single-threaded (the machines are shared)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
