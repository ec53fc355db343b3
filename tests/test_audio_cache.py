"""The audio-only-attention denoiser: its cached path (audio keys/values once per window) equals
its uncached path (the whole sequence under the attention mask); the audio really ignores z."""

import pytest
import torch

from emodiffusion.models.config import ConfigError, DenoiserConfig, TransformerConfig
from emodiffusion.models.emodiffusion import LatentDenoiser


def make(layers=3, emotion=True):
    torch.manual_seed(0)
    cfg = DenoiserConfig(transformer=TransformerConfig(layers=layers, heads=2, ff_dim=32, dropout=0.0),
                         emotion_conditioning=emotion, audio_attention="audio_only")
    return LatentDenoiser(2, 16, 12, cfg).eval()


@pytest.mark.parametrize("layers", [1, 2, 5])
@pytest.mark.parametrize("padded", [False, True])
def test_cached_equals_uncached(layers, padded):
    den = make(layers)
    audio = torch.randn(3, 9, 12)
    mask = torch.ones(3, 9, dtype=torch.bool)
    if padded:
        mask[0, 5:] = False
        mask[2, 1:] = False
    cached, full = den.prepare(audio, mask), den.prepare(audio, mask, cached=False)
    assert cached.cache is not None and full.cache is None
    emo, inten = torch.tensor([1, -1, 4]), torch.tensor([0.3, 0.0, 0.9])
    with torch.no_grad():
        for step in (999, 400, 3):  # one preparation reused by several steps
            z, t = torch.randn(3, 2, 16), torch.full((3,), step)
            a = den.denoise(z, t, cached, emo, inten)
            b = den.denoise(z, t, full, emo, inten)
            assert torch.allclose(a, b, atol=1e-5, rtol=1e-5), (a - b).abs().max()
            g_a = den.guided(z, t, cached, None, emo, inten, scale=2.5)
            g_b = den.guided(z, t, full, None, emo, inten, scale=2.5)
            assert torch.allclose(g_a, g_b, atol=1e-5, rtol=1e-5)
    # training goes through the cached path too: gradients reach the audio projection
    den.train()
    out = den(torch.randn(3, 2, 16), torch.full((3,), 10), audio, mask)
    out.pow(2).mean().backward()
    assert den.audio_proj.weight.grad is not None and den.audio_proj.weight.grad.abs().sum() > 0


def test_audio_tokens_do_not_see_z_but_z_sees_audio():
    from emodiffusion.models.audio_cache import audio_stream
    den = make(3, emotion=False)
    audio = torch.randn(2, 6, 12)
    prepared = den.prepare(audio)
    again = audio_stream(den.transformer, prepared.tokens, None)
    assert all(torch.equal(k, k2) and torch.equal(v, v2) for (k, v), (k2, v2) in zip(prepared.cache, again))
    z, t = torch.randn(2, 2, 16), torch.full((2,), 500)
    with torch.no_grad():
        base = den(z, t, audio)
        assert not torch.allclose(base, den(z, t, audio * 2))


def test_joint_attention_differs_and_config_is_checked():
    den = make(2, emotion=False)
    joint = LatentDenoiser(2, 16, 12, DenoiserConfig(transformer=den.cfg.transformer)).eval()
    joint.load_state_dict(den.state_dict())
    audio, z, t = torch.randn(2, 6, 12), torch.randn(2, 2, 16), torch.full((2,), 500)
    with torch.no_grad():
        assert not torch.allclose(joint(z, t, audio), den(z, t, audio))
    with pytest.raises(ConfigError, match="audio_attention"):
        DenoiserConfig(audio_attention="none").validate(16)
    with pytest.raises(ConfigError, match="audio_attention"):
        DenoiserConfig(fusion="cross", audio_attention="audio_only").validate(16)
