"""The inference pipeline on a tiny untrained model: files, windows, rates, silence, bad input."""

import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
import torch

from emodiffusion.audio.loading import AudioError
from emodiffusion.models.config import ModelConfig
from emodiffusion.models.emodiffusion import EmoDiffusion
from emodiffusion.pipeline import EmoDiffusionPipeline, PipelineSettings

TINY = json.loads((Path(__file__).resolve().parents[1] / "configs" / "tiny-test.json").read_text())["model"]


@pytest.fixture(scope="module")
def pipe():
    torch.manual_seed(0)
    model = EmoDiffusion(ModelConfig.from_json(TINY).validate())
    return EmoDiffusionPipeline(model, PipelineSettings(window_frames=20, overlap_frames=5, steps=3))


def speech_like(seconds, sr=16000, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * sr)) / sr
    gate = (np.sin(2 * np.pi * 2 * t) > 0)
    return (0.3 * np.sin(2 * np.pi * 180 * t) * gate + 0.01 * rng.standard_normal(t.size) * gate).astype(np.float32)


def test_save_and_load_pretrained_give_the_same_animation(pipe, tmp_path):
    pipe.save_pretrained(tmp_path / "p")
    again = EmoDiffusionPipeline.from_pretrained(tmp_path / "p")
    assert again.settings.window_frames == 20
    audio = speech_like(1.5)
    a = pipe(audio, 16000, seed=3).values
    b = again(audio, 16000, seed=3).values
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, pipe(audio, 16000, seed=4).values)  # the seed matters
    with pytest.raises(Exception):
        pipe.save_pretrained(tmp_path / "p")  # no silent overwrite


def test_long_audio_any_rate_stereo_and_fps(pipe, tmp_path):
    audio = speech_like(3.0, sr=44100)
    stereo = np.stack([audio, audio * 0.5], axis=1)
    path = tmp_path / "speech.wav"
    sf.write(path, stereo, 44100)
    anim = pipe(path)
    assert anim.values.shape == (75, 51) and anim.fps == 25  # 3 s -> 75 frames, 20-frame windows
    assert np.all(np.isfinite(anim.values))
    anim60 = pipe(path, fps=60)
    assert anim60.values.shape == (180, 51)
    # the 60 fps curve passes through the 25 fps one at shared instants (t = 0, 0.2 s, ...)
    np.testing.assert_allclose(anim60.values[::12][:15], anim.values[::5][:15], atol=1e-5)


def test_silence_gives_a_closed_still_mouth(pipe):
    anim = pipe(np.zeros(16000 * 2, np.float32), 16000)
    mouth = anim.values[:, list(pipe.model.vae.regions.mouth)]
    assert np.abs(mouth).max() == 0.0


def test_bad_audio_is_refused(pipe, tmp_path):
    with pytest.raises(AudioError, match="zero length"):
        pipe(np.zeros(0, np.float32), 16000)
    bad = speech_like(1.0)
    bad[100] = np.nan
    with pytest.raises(AudioError, match="NaN"):
        pipe(bad, 16000)
    with pytest.raises(AudioError, match="max-duration"):
        pipe(speech_like(3.0), 16000, max_duration=2.0)
    junk = tmp_path / "junk.wav"
    junk.write_bytes(b"RIFF not really a wav file")
    with pytest.raises(AudioError, match="junk.wav"):
        pipe(junk)
    with pytest.raises(ValueError, match="emotion conditioning"):
        pipe(speech_like(1.0), 16000, emotion="happy")


def test_outputs_are_valid_arkit_weights(pipe):
    anim = pipe(speech_like(2.0), 16000)
    assert anim.values.min() >= 0.0 and anim.values.max() <= 1.0
    assert anim.clamped > 0  # the untrained tiny model overshoots; the count says so


def test_temperature_zero_is_one_central_animation(pipe):
    audio = speech_like(1.0)
    a = pipe(audio, 16000, seed=1, temperature=0.0).values
    b = pipe(audio, 16000, seed=2, temperature=0.0).values
    np.testing.assert_array_equal(a, b)  # the seed no longer matters
    with pytest.raises(ValueError, match="temperature"):
        pipe(audio, 16000, temperature=-1.0)


def test_average_is_the_mean_of_that_many_samples(pipe):
    m = pipe.model
    audio = torch.from_numpy(speech_like(0.8))[None].repeat(2, 1)
    audio[1] *= 0.5
    avg, mask = m.generate(audio, average=3, generator=torch.Generator().manual_seed(5))
    each, each_mask = m.generate(audio.repeat_interleave(3, dim=0), generator=torch.Generator().manual_seed(5))
    assert avg.shape == (2, 20, 51) and torch.equal(mask, each_mask[::3])
    torch.testing.assert_close(avg, each.reshape(2, 3, 20, 51).mean(1))
    # the mean of samples varies less across seeds than one sample does
    def spread(k):
        runs = [pipe(audio[0].numpy(), 16000, seed=s, average=k).values for s in range(4)]
        return np.std(np.stack(runs), axis=0).mean()
    assert spread(4) < spread(1)
    with pytest.raises(ValueError, match="average"):
        m.generate(audio, average=0)
    with pytest.raises(ValueError, match="average"):
        PipelineSettings.from_json({"average": 0}, where="pipeline.json")


def test_a_30_fps_model_animates_and_labels_at_30_fps(tmp_path):
    cfg = json.loads(json.dumps(TINY))
    cfg["audio"]["fps"] = 30.0
    torch.manual_seed(0)
    model = EmoDiffusion(ModelConfig.from_json(cfg).validate())
    pipe30 = EmoDiffusionPipeline(model, PipelineSettings(window_frames=24, steps=2))
    assert pipe30.settings.overlap_frames == 6  # timing.default_overlap: a quarter of the window
    anim = pipe30(speech_like(2.0), 16000)
    assert anim.fps == 30.0 and anim.values.shape == (60, 51)  # 2 s at the model's 30 fps, 3 windows
    # another output rate is resampled from the model's 30 fps grid, not from 25
    at60 = pipe30(speech_like(2.0), 16000, fps=60)
    assert at60.fps == 60.0 and at60.values.shape == (120, 51)
    np.testing.assert_allclose(at60.values[::2], anim.values, atol=1e-6)
    # the frame rate survives a save / load round trip with the training window
    pipe30.save_pretrained(tmp_path / "p30")
    again = EmoDiffusionPipeline.from_pretrained(tmp_path / "p30")
    assert again.fps == 30.0
    np.testing.assert_array_equal(again(speech_like(2.0), 16000).values, anim.values)


def test_from_run_reads_the_training_window_saved_with_the_model(pipe, tmp_path):
    from emodiffusion.checkpoint import save_module

    run = tmp_path / "run"
    save_module(run / "emodiffusion", pipe.model, kind="emodiffusion", config=pipe.model.cfg.to_json(),
                extra={"window_frames": 20})
    loaded = EmoDiffusionPipeline.from_run(run)
    assert loaded.settings.window_frames == 20 and loaded.settings.overlap_frames == 5
    old = tmp_path / "old"  # a run from before the window was saved: must be told
    save_module(old / "emodiffusion", pipe.model, kind="emodiffusion", config=pipe.model.cfg.to_json())
    with pytest.raises(ValueError, match="window_frames"):
        EmoDiffusionPipeline.from_run(old)
    assert EmoDiffusionPipeline.from_run(old, window_frames=40).settings.window_frames == 40


def test_sampler_option(pipe):
    audio = speech_like(1.5)
    ddim = pipe(audio, 16000, seed=0).values
    dpm = pipe(audio, 16000, seed=0, sampler="dpmpp").values
    assert dpm.shape == ddim.shape and np.all(np.isfinite(dpm)) and not np.allclose(dpm, ddim)
    assert np.array_equal(dpm, pipe(audio, 16000, seed=0, sampler="dpmpp").values)
    with pytest.raises(ValueError, match="sampler must be one of ddim, dpmpp"):
        pipe(audio, 16000, sampler="euler")
    with pytest.raises(ValueError, match="sampler"):
        PipelineSettings.from_json({"sampler": "heun"}, "pipeline.json")
