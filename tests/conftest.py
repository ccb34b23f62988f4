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


@pytest.fixture
def diagnostic():
    """Loader of a script under diagnostics/ as a module (they are scripts, not a package): diagnostic("name")."""
    import importlib.util
    from pathlib import Path

    def load(name: str):
        path = Path(__file__).resolve().parents[1] / "diagnostics" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod

    return load
