"""The shipped pipeline folder's emotion reader and steering on real speech (needs ../shared)."""

from pathlib import Path

import numpy as np
import pytest

from emodiffusion.blendshapes import DEFAULT_REGIONS
from emodiffusion.cli.animate import DEFAULT_CHECKPOINT
from emodiffusion.windowing import plan_windows

REPO = Path(__file__).resolve().parents[1]
LONG_CLIP = REPO.parent / "shared" / "data" / "real" / "speech" / "ljspeech" / "LJ001-0003.wav"

pytestmark = pytest.mark.skipif(not LONG_CLIP.is_file(), reason=f"{LONG_CLIP} not present (../shared data)")


@pytest.fixture(scope="module")
def pipe():
    import torch

    from emodiffusion.pipeline import EmoDiffusionPipeline

    torch.set_num_threads(1)
    return EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)


def test_the_shipped_folder_has_a_small_reader(pipe):
    assert pipe.reader is not None
    assert (Path(DEFAULT_CHECKPOINT) / "emotion_reader.safetensors").stat().st_size < 300_000


def window_upper_means(pipe, **kw):
    v = pipe(LONG_CLIP, seed=0, **kw).values
    wins = plan_windows(len(v), pipe.settings.window_frames, pipe.settings.overlap_frames)
    assert len(wins) >= 4
    return [float(v[w.start:w.stop][:, list(DEFAULT_REGIONS.upper)].mean()) for w in wins]


@pytest.mark.slow
@pytest.mark.parametrize("emotion", ["sad", "auto"])
def test_the_first_window_is_like_the_others_on_long_real_speech(pipe, emotion):
    """Issue 13: with --emotion sad the first 2 s of LJ001-0003 looked surprised, then dropped."""
    m = window_upper_means(pipe, emotion=emotion)
    assert min(m[1:]) <= m[0] <= max(m[1:]), m
