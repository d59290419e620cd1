"""Shared fixtures of the test suite."""
import pytest
import torch


@pytest.fixture(scope="module")
def one_thread():
    """Run a test module with one torch thread: its tensors are small, one thread is as fast as
    several on an idle machine and avoids oversubscription on a shared one (2 threads made
    test_widgets 8x slower there). Use with ``pytestmark = pytest.mark.usefixtures(...)``."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
