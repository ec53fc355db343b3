"""The shipped pipeline folder's emotion reader and steering on real speech (needs ../shared)."""

from pathlib import Path

import numpy as np
import pytest

from emodiffusion.blendshapes import DEFAULT_REGIONS, MODEL_51
from emodiffusion.pipeline import DEFAULT_CHECKPOINT
from emodiffusion.windows import plan_windows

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
def test_no_first_window_looks_surprised_on_long_real_speech(pipe, emotion, guidance=None):
    """Issue 13: with --emotion sad the first 2 s of LJ001-0003 looked surprised (browOuterUp about
    0.5, the synthetic surprised pose), then dropped to about 0.02. No seed's first window may look
    surprised, and its upper-face mean must not stand above every later window's by a margin.

    The issue's full check, the first window's upper-face mean inside the later windows' min-max,
    is not asserted: an ordinary window passes it only with probability (n - 2) / n (5/7
    here), and over 6 seeds and their means it is missed at both DDIM 2 and DPM-Solver++ 5 (the
    first window slightly less emotional than the rest): benchmarks/first_window.py reports it.
    """
    runs = [window_means(pipe, seed, emotion=emotion, guidance_scale=guidance) for seed in SEEDS]
    later = [m for upper, _ in runs for m in upper[1:]]
    for upper, brow in runs:
        assert brow < 0.2, brow
        assert upper[0] <= 1.5 * max(later), (upper[0], max(later))


@pytest.mark.slow
@pytest.mark.parametrize("emotion", ["sad", "auto"])
def test_on_a_long_take_the_first_window_lies_within_the_later_windows(pipe, emotion):
    """Issue 13's check as it names it, "a test on a long clip": the 32 LJ Speech clips end to end
    (3.5 min, one voice, about 100 windows). With the emotion given or read, each seed's first
    window's upper-face mean lies within the later windows' min-max (benchmarks/first_window.py
    --clips lj-long: 6 of 6 seeds, and their mean). A first window of another kind (the surprised
    pose triples the upper-face mean) would stand outside that range."""
    import torch

    clips = sorted(LONG_CLIP.parent.glob("LJ*.wav"))
    assert len(clips) >= 20
    from emodiffusion.audio.loading import SAMPLE_RATE, load_audio

    take = np.concatenate([load_audio(c, SAMPLE_RATE) for c in clips])
    torch.set_num_threads(1)
    for seed in SEEDS:
        v = pipe(take, SAMPLE_RATE, seed=seed, emotion=emotion).values
        wins = plan_windows(len(v), pipe.settings.window_frames, pipe.settings.overlap_frames)
        upper = [float(v[w.start:w.stop][:, list(DEFAULT_REGIONS.upper)].mean()) for w in wins]
        assert len(upper) > 50
        assert min(upper[1:]) <= upper[0] <= max(upper[1:]), (seed, upper[0], min(upper[1:]), max(upper[1:]))
