"""Small builders shared by tests (not fixtures: plain functions)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from emodiffusion.data.corpus import CorpusWriter
from emodiffusion.emotions import EMOTIONS


def make_tiny_corpus(root: Path, n_clips: int = 6, frames: int = 50, seed: int = 0) -> Path:
    """A corpus of random audio and smooth random blendshapes, every split and emotion present."""
    rng = np.random.default_rng(seed)
    splits = ["train", "train", "train", "train", "val", "test"]
    with CorpusWriter(root, name="tiny") as w:
        for i in range(n_clips):
            n = frames + 7 * i
            audio = (0.1 * rng.standard_normal(n * 640)).astype(np.float32)
            bs = np.clip(np.cumsum(rng.normal(0, 0.05, (n, 51)), axis=0) % 1.0, 0, 1).astype(np.float32)
            w.add(f"clip{i:03d}", audio, bs, split=splits[i % len(splits)], emotion=EMOTIONS[i % 9],
                  intensity=1.0, speaker=f"spk{i % 2}", language="en", text=f"sentence {i}")
    return root
