"""Band limits, pitch shift and formant shift of the training augmentation do what they say."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.signal import lfilter

from emodiffusion.audio.augment import AugmentConfig, augment_clip, band_limit, shift_voice
from emodiffusion.audio.voice_shift import INSTALL_HINT, have_pyworld
from emodiffusion.data.synth.features import pitch_hz
from emodiffusion.models.config import ConfigError

needs_world = pytest.mark.skipif(not have_pyworld(), reason=f"pitch / formant shift need pyworld: {INSTALL_HINT}")
SR = 16000


def vowel(f0=140.0, formant=1000.0, seconds=1.0) -> np.ndarray:
    """A pulse train at ``f0`` through one resonance at ``formant`` (bandwidth 80 Hz)."""
    n = int(seconds * SR)
    x = np.zeros(n)
    x[(np.arange(0, seconds, 1 / f0) * SR).astype(int)] = 1.0
    r = np.exp(-np.pi * 80 / SR)
    a = [1, -2 * r * np.cos(2 * np.pi * formant / SR), r * r]
    y = lfilter([1.0], a, lfilter([1.0], [1, -0.95], x))  # a glottal-ish tilt, then the formant
    return (0.3 * y / np.abs(y).max()).astype(np.float32)


def median_f0(x) -> float:
    f0 = pitch_hz(np.asarray(x, np.float32), len(x) // 640, 25.0)
    return float(np.median(f0[f0 > 0]))


def envelope_peak(x, lo=400, hi=2500) -> float:
    """Frequency of the largest peak of the magnitude spectrum smoothed over 300 Hz."""
    spec = np.abs(np.fft.rfft(np.asarray(x, np.float64) * np.hanning(len(x))))
    freqs = np.fft.rfftfreq(len(x), 1 / SR)
    width = int(300 / (freqs[1] - freqs[0]))
    smooth = np.convolve(spec, np.ones(width) / width, mode="same")
    band = (freqs > lo) & (freqs < hi)
    return float(freqs[band][np.argmax(smooth[band])])


@needs_world
@pytest.mark.parametrize("semitones", [-3.0, 4.0])
def test_pitch_shift_moves_f0_by_the_asked_semitones_and_keeps_length(semitones):
    x = torch.from_numpy(vowel())
    y = shift_voice(x, SR, semitones=semitones)
    assert y.shape == x.shape
    moved = 12 * np.log2(median_f0(y) / median_f0(x))
    assert moved == pytest.approx(semitones, abs=0.5)
    assert envelope_peak(y) == pytest.approx(envelope_peak(x), rel=0.08)  # formants stay


@needs_world
def test_formant_shift_moves_the_resonance_not_the_pitch():
    x = torch.from_numpy(vowel())
    y = shift_voice(x, SR, formant_ratio=1.2)
    assert envelope_peak(y) / envelope_peak(x) == pytest.approx(1.2, abs=0.08)
    assert abs(12 * np.log2(median_f0(y) / median_f0(x))) < 0.3


def test_band_limit_removes_energy_outside_the_band():
    noise = torch.randn(SR, generator=torch.Generator().manual_seed(0))
    out = band_limit(noise, 300.0, 3000.0, SR)
    spec = torch.fft.rfft(out).abs().pow(2)
    freqs = torch.fft.rfftfreq(SR, 1 / SR)
    ref = torch.fft.rfft(noise).abs().pow(2)

    def db(mask):
        return 10 * torch.log10(spec[mask].mean() / ref[mask].mean()).item()
    assert db(freqs > 3150) < -40 and db(freqs < 150) < -40
    assert abs(db((freqs > 500) & (freqs < 2800))) < 0.5


@needs_world
def test_augment_clip_applies_the_new_effects_deterministically():
    cfg = AugmentConfig(enabled=True, noise_prob=0, reverb_prob=0, gain_prob=0, tilt_prob=0, speed_prob=0,
                        band_prob=1.0, lowpass_hz=[3000.0, 3000.0], highpass_hz=[100.0, 100.0],
                        pitch_prob=1.0, pitch_semitones=[3.0, 3.0])
    audio, bs = torch.from_numpy(vowel(seconds=1.0)), torch.rand(25, 51)
    a1, b1 = augment_clip(audio, bs, cfg, torch.Generator().manual_seed(3))
    a2, _ = augment_clip(audio, bs, cfg, torch.Generator().manual_seed(3))
    assert torch.equal(a1, a2) and a1.shape == audio.shape and torch.equal(b1, bs)
    assert 12 * np.log2(median_f0(a1) / median_f0(audio)) == pytest.approx(3.0, abs=0.5)
    spec = torch.fft.rfft(a1).abs().pow(2)
    freqs = torch.fft.rfftfreq(len(a1), 1 / SR)
    assert spec[freqs > 3150].sum() < 1e-6 * spec.sum()


def test_new_effects_are_off_by_default_and_in_the_shipped_configs():
    cfg = AugmentConfig()
    assert cfg.band_prob == cfg.pitch_prob == cfg.formant_prob == 0.0
    root = Path(__file__).resolve().parents[1] / "configs"
    for name in ("shipped.json", "cpu-small.json", "paper.json"):
        block = json.loads((root / name).read_text()).get("train", {}).get("augment", {})
        assert not {"band_prob", "pitch_prob", "formant_prob"} & set(block), name
    # probability 0 draws nothing: after a noise-only clip the stream is where the old code left it
    g1, g2 = torch.Generator().manual_seed(0), torch.Generator().manual_seed(0)
    cfg = AugmentConfig(enabled=True, noise_prob=1.0, reverb_prob=0, gain_prob=0, tilt_prob=0, speed_prob=0)
    augment_clip(torch.zeros(1600), torch.zeros(2, 51), cfg, g1)
    torch.rand((), generator=g2)          # the noise decision
    torch.rand((), generator=g2)          # its SNR
    torch.randn((1600,), generator=g2)    # the noise itself
    assert torch.equal(g1.get_state(), g2.get_state())


def test_bad_band_or_formant_settings_are_refused():
    with pytest.raises(ConfigError, match="highpass_hz < lowpass_hz"):
        AugmentConfig(highpass_hz=[100.0, 4000.0], lowpass_hz=[3000.0, 7000.0]).validate()
    with pytest.raises(ConfigError, match="formant_ratio: must be > 0"):
        AugmentConfig(formant_ratio=[0.0, 1.1]).validate()
    with pytest.raises(ConfigError, match="pitch_prob"):
        AugmentConfig(pitch_prob=1.5).validate()
