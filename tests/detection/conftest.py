import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    """Tests run single-threaded (the machine is shared); performance lives in `simval bench detector`."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
