"""Long audio: the incremental window join equals the all-at-once one; the envelope converts one
frame window at a time (the same numbers as a float64 copy of the whole, without the copy); the
progress bar appears only for long files on a terminal."""

import io
import tracemalloc

import numpy as np
import pytest
import torch

from emodiffusion.audio.features import speech_envelope
from emodiffusion.pipeline import progress_bar
from emodiffusion.windows import WindowJoiner, crossfade, join_windows, plan_windows


def whole_join(windows, outputs, frames):
    """The reference: every window written into one float64 sequence, overlaps crossfaded in place."""
    out = np.zeros((frames, outputs[0].shape[1]), dtype=np.float64)
    covered = 0
    for w, y in zip(windows, outputs):
        n = max(0, covered - w.start)
        if n:
            out[w.start:covered] = crossfade(out[w.start:covered], y[:n])
        out[covered:w.stop] = y[n:]
        covered = w.stop
    return out.astype(np.float32)


@pytest.mark.parametrize("frames,window,overlap", [(7, 20, 5), (20, 20, 5), (21, 20, 5), (95, 50, 12),
                                                   (333, 50, 12), (61, 20, 15), (400, 30, 0)])
def test_incremental_join_equals_the_whole_join_bit_for_bit(frames, window, overlap):
    rng = np.random.default_rng(frames)
    windows = plan_windows(frames, window, overlap)
    outs = [rng.standard_normal((w.length, 5)).astype(np.float32) for w in windows]
    joiner = WindowJoiner(windows, frames, 5)
    parts = [joiner.add(y) for y in outs]
    assert np.array_equal(np.concatenate(parts), whole_join(windows, outs, frames))
    assert np.array_equal(join_windows(windows, outs, frames), whole_join(windows, outs, frames))
    assert sum(len(p) for p in parts[:-1]) == windows[-1].start  # frames handed back as soon as final
    with pytest.raises(ValueError, match="already added"):
        joiner.add(outs[0])


def test_joiner_refuses_a_wrong_shape():
    joiner = WindowJoiner(plan_windows(60, 20, 5), 60, 3)
    with pytest.raises(ValueError, match="expected"):
        joiner.add(np.zeros((19, 3), np.float32))


def _envelope_of_a_float64_copy(audio, hop, frames):  # the envelope as first written
    audio = np.asarray(audio, np.float64)
    half = int(round(hop))
    out = np.zeros(frames)
    for k in range(frames):
        c = int(round(k * hop))
        w = audio[max(0, c - half):c + half]
        out[k] = np.sqrt(np.mean(w * w)) if w.size else 0.0
    return out


def test_envelope_equals_the_float64_copy_without_making_it():
    audio = np.random.default_rng(0).standard_normal(16000 * 30 + 123).astype(np.float32) * 0.1
    frames = int(round(len(audio) / 640))
    tracemalloc.start()
    env = speech_envelope(audio, 640, frames=frames)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert np.array_equal(env, _envelope_of_a_float64_copy(audio, 640, frames))
    assert peak < audio.nbytes / 4  # per window: no copy of the whole audio (float64 would be 2x its bytes)


@pytest.mark.parametrize("hop, extra", [(640, 3), (16000 / 60, 0), (16000 / 30, -2)])
def test_envelope_blocks_and_the_cut_windows_at_the_ends_equal_one_window_at_a_time(monkeypatch, hop, extra):
    import emodiffusion.audio.features as enc

    audio = np.random.default_rng(1).standard_normal(16000 * 2 + 77).astype(np.float32) * 0.2
    frames = int(len(audio) / hop) + extra
    monkeypatch.setattr(enc, "ENVELOPE_BLOCK", 3)
    assert np.array_equal(speech_envelope(audio, hop, frames=frames), _envelope_of_a_float64_copy(audio, hop, frames))


def test_pipeline_joins_many_batches_as_the_whole_join_would(monkeypatch):
    from tests.test_pipeline import TINY, speech_like
    from emodiffusion.models.config import ModelConfig
    from emodiffusion.models.emodiffusion import EmoDiffusion
    from emodiffusion.pipeline import EmoDiffusionPipeline, PipelineSettings

    torch.manual_seed(0)
    model = EmoDiffusion(ModelConfig.from_json(TINY).validate())
    pipe = EmoDiffusionPipeline(model, PipelineSettings(window_frames=20, overlap_frames=5, steps=2, batch_windows=2,
                                                        silence_gate=False))
    seen = []

    def fake_generate(audio, lengths, *, num_frames, **kw):  # a function of each window's own samples
        y = torch.sigmoid(audio.reshape(audio.shape[0], num_frames, -1)[..., :51] * 3)
        seen.append(y)
        return y, None
    monkeypatch.setattr(model, "generate", fake_generate)
    audio = speech_like(7.3)
    anim = pipe(audio, 16000, progress=False)
    frames = int(round(len(audio) / 640))
    windows = plan_windows(frames, 20, 5)
    assert len(seen) == (len(windows) + 1) // 2 > 3  # several batches
    outs = [y[i].numpy() for y in seen for i in range(y.shape[0])]
    outs = [o[:w.length] for o, w in zip(outs, windows)]
    assert np.array_equal(anim.values, np.clip(join_windows(windows, outs, frames), 0, 1))


def test_progress_bar_only_for_long_audio_on_a_terminal():
    class Tty(io.StringIO):
        def isatty(self):
            return True
    items = [1, 2, 3]
    assert progress_bar(items, seconds=3600, stream=io.StringIO()) is items  # a pipe or a log: no bar
    assert progress_bar(items, seconds=30, stream=Tty()) is items            # short: no bar
    tty = Tty()
    assert list(progress_bar(items, seconds=3600, stream=tty)) == items
    assert "animating 60.0 min" in tty.getvalue()
