"""Fixtures shared by the client tests that drive torch (TorchRL, BenchMARL, the
users'-library recipes)."""

from __future__ import annotations

import warnings
from collections.abc import Iterator

import pytest


@pytest.fixture
def torch_one_thread_quiet() -> Iterator[None]:
    """torch on one intra-op thread (deterministic, and no OpenMP barrier waits on
    a shared machine), the clients' deprecation and future warnings silenced;
    the thread count is restored afterwards."""
    torch = pytest.importorskip("torch")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        yield
    torch.set_num_threads(threads)
