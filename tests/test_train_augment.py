import math

import pytest
import torch

from emodiffusion.audio.augment import (AugmentConfig, add_noise, add_reverb, augment_clip, spectral_tilt, stretch,
                                        synthetic_impulse_response)
from emodiffusion.models.config import ConfigError


def tone(seconds=1.0, hz=440.0, amp=0.3, sr=16000):
    t = torch.arange(int(seconds * sr)) / sr
    return amp * torch.sin(2 * math.pi * hz * t)


def only(**kw) -> AugmentConfig:
    base = dict(enabled=True, noise_prob=0.0, reverb_prob=0.0, gain_prob=0.0, tilt_prob=0.0, speed_prob=0.0)
    base.update(kw)
    return AugmentConfig(**base)


def test_disabled_is_identity():
    a, bs = tone(), torch.rand(25, 51)
    out_a, out_bs = augment_clip(a, bs, AugmentConfig(enabled=False), torch.Generator().manual_seed(0))
    assert out_a is a and out_bs is bs


def test_noise_at_the_requested_snr():
    a = tone()
    noisy = add_noise(a, 10.0, torch.Generator().manual_seed(0))
    snr = 10 * math.log10(a.pow(2).mean() / (noisy - a).pow(2).mean())
    assert snr == pytest.approx(10.0, abs=0.01)


def test_impulse_response_decays_60_db_in_rt60():
    ir = synthetic_impulse_response(0.4, 16000, torch.Generator().manual_seed(0))
    assert ir.shape[0] == 6400 and ir.norm().item() == pytest.approx(1.0, rel=1e-5)
    # the envelope: energy of the last 10 ms vs the 10 ms after the direct path, about -54 dB
    early = ir[1:161].pow(2).mean()
    late = ir[-160:].pow(2).mean()
    assert -62 < 10 * math.log10(late / early) < -46


def test_reverb_smears_a_click_in_time():
    click = torch.zeros(16000)
    click[1000] = 0.5
    wet = add_reverb(click, 0.5, 0.5, 16000, torch.Generator().manual_seed(0))
    assert wet.shape == click.shape
    assert wet[2000:8000].abs().max() > 1e-3 and wet[:1000].abs().max() < 1e-6  # causal tail (FFT rounding only)


def test_tilt_changes_balance_not_level():
    low, high = tone(hz=200), tone(hz=6000)
    mix = low + high
    bright = spectral_tilt(mix, 0.6)
    spec_in, spec_out = torch.fft.rfft(mix).abs(), torch.fft.rfft(bright).abs()
    assert spec_out[6000] / spec_out[200] > 2 * spec_in[6000] / spec_in[200]
    assert bright.norm().item() == pytest.approx(mix.norm().item(), rel=1e-4)


def test_gain_and_never_clipping():
    a = tone(amp=0.5)
    out, _ = augment_clip(a, torch.rand(25, 51), only(gain_prob=1.0, gain_db=[20.0, 20.0]), torch.Generator().manual_seed(0))
    assert out.abs().max().item() == pytest.approx(1.0)  # scaled down, not clipped
    assert torch.allclose(out / out.abs().max(), a / a.abs().max(), atol=1e-6)
    quiet, _ = augment_clip(a, torch.rand(25, 51), only(gain_prob=1.0, gain_db=[-6.0, -6.0]), torch.Generator().manual_seed(0))
    assert torch.allclose(quiet, a * 10 ** (-6 / 20), atol=1e-6)


def test_speed_keeps_audio_and_blendshapes_in_sync():
    a = tone(seconds=1.0)  # 25 frames
    bs = torch.linspace(0, 1, 25).unsqueeze(1).expand(25, 51).clone()
    out_a, out_bs = augment_clip(a, bs, only(speed_prob=1.0, speed=[1.25, 1.25]), torch.Generator().manual_seed(0))
    assert out_bs.shape == (20, 51) and out_a.shape[0] == 20 * 640
    assert out_bs[0, 0].item() == 0.0 and out_bs[-1, 0].item() == pytest.approx(1.0)
    # the tone rises in pitch by the speed factor
    spec = torch.fft.rfft(out_a).abs()
    peak_hz = spec.argmax().item() * 16000 / out_a.shape[0]
    assert peak_hz == pytest.approx(440 * 1.25, rel=0.02)
    assert stretch(torch.tensor([0.0, 2.0]), 3).tolist() == [0.0, 1.0, 2.0]


def test_reproducible_from_the_generator():
    cfg = AugmentConfig(enabled=True, noise_prob=1.0, reverb_prob=1.0, gain_prob=1.0, tilt_prob=1.0, speed_prob=1.0)
    a, bs = tone(), torch.rand(25, 51)
    x1, b1 = augment_clip(a, bs, cfg, torch.Generator().manual_seed(3))
    x2, b2 = augment_clip(a, bs, cfg, torch.Generator().manual_seed(3))
    x3, _ = augment_clip(a, bs, cfg, torch.Generator().manual_seed(4))
    assert torch.equal(x1, x2) and torch.equal(b1, b2)
    assert x1.shape != x3.shape or not torch.allclose(x1, x3)


def test_config_validation():
    with pytest.raises(ConfigError, match="noise_prob"):
        AugmentConfig(noise_prob=1.5).validate()
    with pytest.raises(ConfigError, match="snr_db"):
        AugmentConfig(snr_db=[30, 5]).validate()
    with pytest.raises(ConfigError, match="tilt"):
        AugmentConfig(tilt=[-1.5, 0.2]).validate()
