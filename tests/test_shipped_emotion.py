"""The shipped pipeline folder's emotion reader and steering on real speech (needs ../shared)."""

from pathlib import Path

import numpy as np
import pytest

from emodiffusion.blendshapes import DEFAULT_REGIONS, MODEL_51
from emodiffusion.pipeline import DEFAULT_CHECKPOINT
from emodiffusion.pipeline import plan_windows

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


SEEDS = (0, 1, 2)
BROW_OUTER = [MODEL_51.index("browOuterUpLeft"), MODEL_51.index("browOuterUpRight")]


def window_means(pipe, seed, **kw):
    v = pipe(LONG_CLIP, seed=seed, **kw).values
    wins = plan_windows(len(v), pipe.settings.window_frames, pipe.settings.overlap_frames)
    assert len(wins) >= 4
    upper = [float(v[w.start:w.stop][:, list(DEFAULT_REGIONS.upper)].mean()) for w in wins]
    return upper, float(v[wins[0].start:wins[0].stop][:, BROW_OUTER].mean())


@pytest.mark.slow
@pytest.mark.parametrize("emotion", ["sad", "auto"])
def test_the_first_window_is_like_the_others_on_long_real_speech(pipe, emotion, guidance=None):
    """Issue 13: with --emotion sad the first 2 s of LJ001-0003 looked surprised, then dropped.

    Each seed's first-window upper-face mean must lie within the min-max of the later windows'
    means (pooled over three seeds: one sample's windows also differ by their blinks), and no
    first window may look surprised (browOuterUp 0.5 in the surprised pose; later windows ~0.02).
    """
    runs = [window_means(pipe, seed, emotion=emotion, guidance_scale=guidance) for seed in SEEDS]
    later = [m for upper, _ in runs for m in upper[1:]]
    for upper, brow in runs:
        assert min(later) <= upper[0] <= max(later), (upper[0], min(later), max(later))
        assert brow < 0.2, brow
