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


@pytest.fixture(scope="session")
def tiny_corpus(tmp_path_factory) -> Path:
    """8 clips of random audio and smooth random faces, 20 frames each: enough for a training run
    of every stage (read only; each test trains into its own tmp_path)."""
    from tests.helpers import make_tiny_corpus

    return make_tiny_corpus(tmp_path_factory.mktemp("corpus") / "c", n_clips=8, frames=20)


@pytest.fixture(autouse=True, scope="session")
def one_torch_thread():
    """The tests' models are tiny: one thread is fastest, and far faster on a shared, busy machine."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
