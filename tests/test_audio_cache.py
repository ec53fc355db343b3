"""The audio-only-attention denoiser: its cached path (audio keys/values once per window) equals
its uncached path (the whole sequence under the attention mask); the audio really ignores z."""

import pytest
import torch

from emodiffusion.models.config import ConfigError, DenoiserConfig, TransformerConfig
from emodiffusion.models.denoiser import LatentDenoiser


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


# -- both regions in one pass (RegionPair) -----------------------------------------------------------
def _model(layers=3, attention="audio_only", **diffusion):
    import json
    from pathlib import Path

    from emodiffusion.models.config import ModelConfig
    from emodiffusion.models.emodiffusion import EmoDiffusion

    cfg = json.loads((Path(__file__).resolve().parents[1] / "configs" / "tiny-test.json").read_text())["model"]
    cfg["vae"]["vae"]["latent_tokens"] = 2
    cfg["denoiser"].update(audio_attention=attention, emotion_conditioning=True)
    cfg["denoiser"]["transformer"]["layers"] = layers
    cfg["diffusion"].update(diffusion)
    torch.manual_seed(0)
    return EmoDiffusion(ModelConfig.from_json(cfg, where="tiny-test").validate()).eval()


@pytest.mark.parametrize("layers", [1, 2, 5])
@pytest.mark.parametrize("padded", [False, True])
def test_regions_at_once_equal_each_region_alone(layers, padded):
    from emodiffusion.models.audio_cache import RegionPair
    from emodiffusion.models.denoiser import guided_output

    model = _model(layers)
    dens = list(model.denoisers.values())
    for den in dens[1:]:  # the regions must differ, or a mix-up of their weights would pass
        with torch.no_grad():
            for q in den.parameters():
                q.add_(0.1 * torch.randn_like(q))
    audio = torch.randn(3, 9, 16)
    mask = torch.ones(3, 9, dtype=torch.bool)
    if padded:
        mask[0, 5:] = False
    prepared = [d.prepare(audio, mask) for d in dens]
    pair = RegionPair(dens)
    paired = pair.prepare(prepared)
    emo, inten = torch.tensor([1, -1, 4]), torch.tensor([0.3, 0.0, 0.9])
    soft = torch.softmax(torch.randn(3, 9), dim=1)
    with torch.no_grad():
        for step in (999, 3):
            z, t = torch.randn(3, len(dens), 2, 16), torch.full((3,), step)
            alone = torch.stack([d.denoise(z[:, r], t, p, emo, inten) for r, (d, p) in enumerate(zip(dens, prepared))], 1)
            together = pair.denoise(z, t, paired, emo, inten)
            assert together.shape == z.shape
            assert torch.allclose(together, alone, atol=1e-5, rtol=1e-5), (together - alone).abs().max()
            for e in (emo, soft):
                alone = torch.stack([d.guided(z[:, r], t, p, None, e, inten, 2.5) for r, (d, p) in enumerate(zip(dens, prepared))], 1)
                together = guided_output(pair.denoise, z, t, paired, e, inten, 2.5, True)
                assert torch.allclose(together, alone, atol=1e-5, rtol=1e-5), (together - alone).abs().max()


def _one_at_a_time(self, cond, mask, shape, sampler, temperature, conditions, sample):
    return {p: self._sample_region(d, cond, mask, shape, sampler, temperature, conditions, sample) for p, d in self.denoisers.items()}


@pytest.mark.parametrize("sampler,temperature", [("ddim", 1.0), ("ddim", 0.0), ("dpmpp", 1.0), ("dpmpp", 0.5)])
def test_generate_samples_the_regions_at_once_as_it_would_one_at_a_time(monkeypatch, sampler, temperature):
    from emodiffusion.models.emodiffusion import EmoDiffusion

    model = _model()
    audio = torch.randn(2, 16000) * 0.1
    kw = dict(num_frames=20, steps=4, sampler=sampler, temperature=temperature,
              emotion=torch.tensor([2, -1]), intensity=torch.tensor([0.7, 0.0]), guidance_scale=2.0)
    at_once, _ = model.generate(audio, generator=torch.Generator().manual_seed(3), **kw)
    monkeypatch.setattr(EmoDiffusion, "_sample_regions_at_once", _one_at_a_time)
    alone, _ = model.generate(audio, generator=torch.Generator().manual_seed(3), **kw)
    assert torch.allclose(at_once, alone, atol=1e-5), (at_once - alone).abs().max()
    if temperature > 0:  # the starting noise is used: another seed, another face
        assert not torch.allclose(at_once, model.generate(audio, generator=torch.Generator().manual_seed(4), **kw)[0])


def test_noise_between_steps_or_joint_attention_keep_the_regions_one_at_a_time(monkeypatch):
    """DDIM with eta > 0 (given, or the model's own) draws noise at every step, region after region:
    pairing would change the draws. Joint attention has no cache to pair."""
    from emodiffusion.models.emodiffusion import EmoDiffusion

    def refuse(*a, **k):
        raise AssertionError("paired")
    monkeypatch.setattr(EmoDiffusion, "_sample_regions_at_once", refuse)
    run = lambda model, **kw: model.generate(torch.randn(1, 8000) * 0.1, num_frames=10, steps=3,  # noqa: E731
                                             generator=torch.Generator().manual_seed(0), **kw)
    run(_model(), eta=1.0)
    run(_model(eta=0.5))
    for sampler in ("ddim", "dpmpp"):
        run(_model(attention="joint"), sampler=sampler)
    with pytest.raises(AssertionError, match="paired"):
        run(_model())
    with pytest.raises(AssertionError, match="paired"):
        run(_model(eta=0.5), eta=0.0)
