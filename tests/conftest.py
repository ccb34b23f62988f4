"""Shared test fixtures."""

import pytest


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Tiny models on a shared 2-core machine: one torch thread is fastest and avoids contention."""
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is in the lock file
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)
