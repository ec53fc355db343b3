"""emodiffusion.stream: chunking never changes the frames, the look-ahead bound, offline's frame count."""

from __future__ import annotations

import numpy as np
import pytest

from emodiffusion.pipeline import DEFAULT_CHECKPOINT
from emodiffusion.pipeline import EmoDiffusionPipeline
from emodiffusion.stream import HOP_SAMPLES, StreamGenerator, StreamLayout, stream_frames

STEPS = 2


@pytest.fixture(scope="module")
def pipe():
    return EmoDiffusionPipeline.from_pretrained(DEFAULT_CHECKPOINT)


def speechlike(seconds: float, seed: int = 0) -> np.ndarray:
    """Syllable-rate bursts of a buzzy tone with silent gaps (so the silence gate acts too)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * 16000)) / 16000
    env = np.clip(np.sin(2 * np.pi * 3.1 * t), 0, None) ** 2 * (np.sin(2 * np.pi * 0.4 * t) > -0.3)
    tone = np.sin(2 * np.pi * 140 * t) + 0.5 * np.sin(2 * np.pi * 900 * t) + 0.05 * rng.standard_normal(len(t))
    return (0.3 * env * tone).astype(np.float32)


def test_chunk_size_never_changes_the_frames(pipe):
    audio = speechlike(3.0)
    whole = stream_frames(pipe, audio, len(audio), steps=STEPS, seed=5)
    for chunk in (1, 160, 7919):
        np.testing.assert_array_equal(stream_frames(pipe, audio, chunk, steps=STEPS, seed=5), whole,
                                      err_msg=f"chunks of {chunk} samples")
    other = stream_frames(pipe, audio, 7919, steps=STEPS, seed=6)
    assert np.abs(other - whole).max() > 1e-3, "the seed must matter"


@pytest.mark.parametrize("samples", [100, 640 * 3 + 17, 640 * 6, 640 * 7 + 400, 16000 * 2 + 333, 16000 * 5 + 320])
def test_frame_count_equals_offline(pipe, samples):
    audio = speechlike(samples / 16000 + 0.01, seed=1)[:samples]
    streamed = stream_frames(pipe, audio, 1000, steps=STEPS, seed=0)
    offline = pipe(audio, 16000, steps=STEPS, seed=0).values
    assert streamed.shape == offline.shape
    assert streamed.dtype == np.float32 and streamed.min() >= 0.0 and streamed.max() <= 1.0


def test_lookahead_bound_by_emitting_time_bookkeeping(pipe):
    audio = speechlike(4.0, seed=2)
    gen = StreamGenerator(pipe, steps=STEPS, seed=0)
    assert gen.lookahead_samples == 5 * HOP_SAMPLES   # 200 ms at 25 fps
    chunk, emitted_in_push = 160, 0
    for i in range(0, len(audio), chunk):
        emitted_in_push += len(gen.push(audio[i:i + chunk]))
    gen.flush()
    frames = len(gen.needs)
    ends = (np.arange(frames) + 1) * HOP_SAMPLES           # the last sample of each frame
    needs, heard = np.array(gen.needs), np.array(gen.heard_at)
    assert (needs - ends <= gen.lookahead_samples).all(), "a frame depended on audio past the look-ahead"
    assert (heard[:emitted_in_push] >= needs[:emitted_in_push]).all(), "a frame came out before its audio"
    # and each came out with the chunk that completed its audio, not later
    assert (heard[:emitted_in_push] - needs[:emitted_in_push] < chunk).all()
    assert emitted_in_push >= frames - 6, "only the end of the audio may wait for flush()"


def test_longer_lookahead_and_clear_errors(pipe):
    gen = StreamGenerator(pipe, steps=STEPS, lookahead_ms=400)
    assert gen.layout == StreamLayout(window=50, hop=3, overlap=2, right=6)
    with pytest.raises(ValueError, match="look-ahead 80 ms .* too short"):
        StreamGenerator(pipe, lookahead_ms=80)
    with pytest.raises(ValueError, match="mono samples"):
        gen.push(np.zeros((10, 2), np.float32))
    with pytest.raises(ValueError, match="int16"):
        gen.push(np.zeros(10, np.int32))
    with pytest.raises(ValueError, match="NaN"):
        gen.push(np.array([np.nan], np.float32))
    with pytest.raises(ValueError, match="no audio"):
        StreamGenerator(pipe, steps=STEPS).flush()
    gen.push(np.zeros(1000, np.float32))
    gen.flush()
    with pytest.raises(RuntimeError, match="after flush"):
        gen.push(np.zeros(10, np.float32))


def test_no_seam_between_windows(pipe):
    """Frame-to-frame change across a join is no larger than inside a segment, and overall no
    larger than offline's (fresh noise per window would make it jitter: about 1.3 times offline's)."""
    audio = speechlike(6.0, seed=3)
    y = stream_frames(pipe, audio, 4000, steps=STEPS, seed=0)
    step = np.abs(np.diff(y, axis=0)).mean(axis=1)     # change from frame f to f + 1
    hop, overlap = 3, 2
    joins = np.array([f for f in range(len(step)) if (f + 1) % hop == 0])  # f + 1 opens a new segment
    inside = np.setdiff1d(np.arange(len(step)), joins)
    assert step[joins].mean() < 1.5 * step[inside].mean(), (step[joins].mean(), step[inside].mean())
    offline = np.abs(np.diff(pipe(audio, 16000, steps=STEPS, seed=0).values, axis=0)).mean()
    assert step.mean() < 1.15 * offline, (step.mean(), offline)


def test_audio_buffer_stays_bounded(pipe):
    gen = StreamGenerator(pipe, steps=1, seed=0)
    audio = speechlike(20.0, seed=4)
    for i in range(0, len(audio), 16000):
        gen.push(audio[i:i + 16000])
    assert len(gen._buf) <= 16000 * 8 and gen._base > 16000 * 10
    assert len(gen.flush()) + gen._emitted - len(gen.needs) >= 0
    assert len(gen.needs) == 500


def test_emotion_is_passed_through(pipe):
    audio = speechlike(2.0, seed=5)
    plain = stream_frames(pipe, audio, 4000, steps=STEPS, seed=0)
    happy = stream_frames(pipe, audio, 4000, steps=STEPS, seed=0, emotion="happy", intensity=1.0)
    assert np.abs(plain - happy).max() > 1e-3
    with pytest.raises(ValueError, match="intensity"):
        StreamGenerator(pipe, intensity=0.5)


def test_stream_predictor_gives_benchmarks_the_stream(pipe):
    from emodiffusion.stream import StreamPredictor

    audio = speechlike(2.0, seed=6)
    want = stream_frames(pipe, audio, 320, steps=STEPS, seed=2)
    pred = StreamPredictor(pipe, steps=STEPS)
    np.testing.assert_array_equal(pred.predict(audio, len(want), seed=2), want)
    longer = pred.predict(audio, len(want) + 3, seed=2)
    assert longer.shape == (len(want) + 3, 51) and (longer[-3:] == want[-1]).all()


def test_the_stream_samples_with_ddim_whatever_pipeline_json_says(pipe, monkeypatch):
    monkeypatch.setattr(pipe.settings, "sampler", "dpmpp")  # a pipeline.json that names another sampler
    used = []
    real = pipe.generate_pieces

    def spy(pieces, **kw):
        used.append(kw["sampler"])
        return real(pieces, **kw)
    monkeypatch.setattr(pipe, "generate_pieces", spy)
    audio = speechlike(1.0, seed=7)
    stream_frames(pipe, audio, 4000, steps=STEPS, seed=0)
    stream_frames(pipe, audio, 4000, steps=STEPS, seed=0, sampler="dpmpp")
    n = len(used) // 2
    assert n > 0 and used[:n] == ["ddim"] * n and used[n:] == ["dpmpp"] * n
