"""Shared test fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# ../shared beside the repository root (CI copies it there); override with EMODIFFUSION_SHARED.
SHARED = Path(os.environ.get("EMODIFFUSION_SHARED", Path(__file__).resolve().parents[1].parent / "shared"))


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not (SHARED / "data" / "real").is_dir():
        pytest.skip(f"real data not present: {SHARED / 'data' / 'real'} is absent")
    return SHARED


@pytest.fixture(autouse=True, scope="session")
def one_torch_thread():
    """The tests' models are tiny: one thread is fastest, and far faster on a shared, busy machine."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
