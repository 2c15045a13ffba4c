"""Fixtures of the trainer tests: single-threaded torch (the machine's cores are shared)."""

import pytest

torch = pytest.importorskip("torch", reason="needs the [train] extra: pip install 'kitti-prep[train]'")


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    """Run torch single-threaded: on a busy 2-core machine OpenMP spinning costs 50x."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
