import pytest
import torch

from emodiffusion.models.config import DenoiserConfig, TransformerConfig
from emodiffusion.models.denoiser import LatentDenoiser


TINY = TransformerConfig(layers=3, heads=2, ff_dim=32, dropout=0.0)


def make(fusion="concat", emotion=False, n=1, drop=0.1):
    torch.manual_seed(0)
    return LatentDenoiser(n, 16, 12, DenoiserConfig(transformer=TINY, fusion=fusion, emotion_conditioning=emotion,
                                                    cond_drop_prob=drop)).eval()


@pytest.mark.parametrize("fusion", ["concat", "cross"])
def test_output_shape_and_audio_padding_respected(fusion):
    den = make(fusion, n=3)
    z, t = torch.randn(1, 3, 16), torch.tensor([500])
    audio = torch.randn(1, 6, 12)
    mask = torch.tensor([[True] * 4 + [False] * 2])
    garbage = audio.clone()
    garbage[:, 4:] = 50.0
    eps = den(z, t, audio, mask)
    assert eps.shape == (1, 3, 16)
    assert torch.allclose(eps, den(z, t, garbage, mask), atol=1e-5)
    assert torch.allclose(eps, den(z, t, audio[:, :4]), atol=1e-5)


@pytest.mark.parametrize("fusion", ["concat", "cross"])
def test_depends_on_audio_timestep_and_latent(fusion):
    den = make(fusion)
    z, audio = torch.randn(2, 1, 16), torch.randn(2, 5, 12)
    base = den(z, torch.tensor([10, 10]), audio)
    assert not torch.allclose(base, den(z, torch.tensor([900, 900]), audio))
    assert not torch.allclose(base, den(z, torch.tensor([10, 10]), audio.flip(1)))
    assert not torch.allclose(base, den(z + 1, torch.tensor([10, 10]), audio))


def test_concat_reads_output_at_latent_positions():
    den = make("concat", n=2)
    assert den.num_prefix == 3
    z = torch.randn(1, 2, 16)
    eps = den(z, torch.tensor([3]), torch.randn(1, 4, 12))
    assert eps.shape == (1, 2, 16)


def test_emotion_conditioning_null_and_guidance():
    den = make(emotion=True)
    z, t, audio = torch.randn(2, 1, 16), torch.tensor([100, 100]), torch.randn(2, 5, 12)
    happy = torch.tensor([4, 4])
    null = torch.tensor([-1, -1])
    e_happy = den(z, t, audio, None, happy, torch.tensor([1.0, 1.0]))
    e_null = den(z, t, audio, None, null)
    assert not torch.allclose(e_happy, e_null)
    # the null condition ignores intensity; a real label does not
    assert torch.allclose(e_null, den(z, t, audio, None, null, torch.tensor([0.2, 0.9])))
    assert not torch.allclose(e_happy, den(z, t, audio, None, happy, torch.tensor([0.5, 0.5])))
    assert torch.allclose(den(z, t, audio), e_null)  # no label given = null
    # classifier-free guidance: scale 1 is the conditional prediction, scale s extrapolates
    assert torch.allclose(den.guided(z, t, audio, None, happy, torch.ones(2), scale=1.0), e_happy, atol=1e-6)
    g = den.guided(z, t, audio, None, happy, torch.ones(2), scale=3.0)
    assert torch.allclose(g, e_null + 3.0 * (e_happy - e_null), atol=1e-5)
    with pytest.raises(ValueError, match="emotion labels"):
        den(z, t, audio, None, torch.tensor([9, 0]))


def test_guidance_runs_one_plain_call_when_there_is_nothing_to_guide():
    """guided_output decides alone when guidance would only double the work: no emotion module,
    no label, or scale 1 give one call with the arguments as passed; a label at scale != 1 one
    call on the doubled batch (conditional, then null); soft weights two calls (cond, then null)."""
    from emodiffusion.models.denoiser import PreparedAudio, guided_output

    calls = []

    def denoise(z, t, audio, emotion, intensity):
        calls.append((z.shape[0], audio.tokens.shape[0], None if emotion is None else emotion.tolist()))
        return z * 2.0

    z, t = torch.randn(2, 1, 16), torch.tensor([5, 5])
    audio = PreparedAudio(torch.randn(2, 3, 16), None)
    label, level = torch.tensor([4, 1]), torch.ones(2)
    for conditioned, emotion, scale in ((False, label, 3.0), (True, None, 3.0), (True, label, 1.0)):
        calls.clear()
        out = guided_output(denoise, z, t, audio, emotion, level, scale, conditioned)
        assert torch.equal(out, z * 2.0)
        assert calls == [(2, 2, None if emotion is None else [4, 1])], (conditioned, emotion, scale)
    calls.clear()
    guided_output(denoise, z, t, audio, label, level, 3.0, True)
    assert calls == [(4, 4, [4, 1, -1, -1])]
    calls.clear()
    guided_output(denoise, z, t, audio, torch.full((2, 9), 1 / 9), level, 3.0, True)
    assert [c[:2] for c in calls] == [(2, 2), (2, 2)] and calls[1][2] == [-1, -1]


def test_condition_dropout():
    den = make(emotion=True, drop=0.5)
    labels = torch.full((4000,), 3)
    dropped = den.drop_conditions(labels, generator=torch.Generator().manual_seed(0))
    frac = (dropped == -1).float().mean().item()
    assert 0.45 < frac < 0.55 and set(dropped.unique().tolist()) == {-1, 3}
    plain = make(emotion=False)
    assert torch.equal(plain.drop_conditions(labels), labels)
    with pytest.raises(ValueError, match="without emotion"):
        plain(torch.randn(1, 1, 16), torch.tensor([1]), torch.randn(1, 3, 12), None, torch.tensor([2]))


def test_bad_shapes():
    den = make()
    with pytest.raises(ValueError, match="z_t"):
        den(torch.randn(1, 2, 16), torch.tensor([1]), torch.randn(1, 3, 12))
    with pytest.raises(ValueError, match="audio_mask"):
        den(torch.randn(1, 1, 16), torch.tensor([1]), torch.randn(1, 3, 12), torch.ones(1, 4, dtype=torch.bool))


def test_whole_model_generate_and_latent_normaliser(monkeypatch):
    from emodiffusion.models.config import (AdapterConfig, AudioEncoderConfig, DenoiserConfig, DiffusionConfig,
                                            DualVAEConfig, ModelConfig, VAEConfig)
    from emodiffusion.models.emodiffusion import EmoDiffusion, LatentNormalizer

    torch.manual_seed(0)
    cfg = ModelConfig(audio=AudioEncoderConfig(out_dim=16, n_mels=20, transformer=TransformerConfig(layers=1, heads=2, ff_dim=16, dropout=0.0)),
                      vae=DualVAEConfig(vae=VAEConfig(latent_dim=16, transformer=TINY)),
                      denoiser=DenoiserConfig(transformer=TINY),
                      adapter=AdapterConfig(d_model=16, transformer=TransformerConfig(layers=4, heads=2, ff_dim=16, dropout=0.0)),
                      diffusion=DiffusionConfig(sample_steps=4))
    model = EmoDiffusion(cfg)
    audio = torch.randn(2, 640 * 8) * 0.1
    g = lambda: torch.Generator().manual_seed(0)
    bs, mask = model.generate(audio, torch.tensor([640 * 8, 640 * 5]), generator=g())
    assert bs.shape == (2, 8, 51) and mask.sum(1).tolist() == [8, 5] and torch.all(bs[1, 5:] == 0)
    again, _ = model.generate(audio, torch.tensor([640 * 8, 640 * 5]), generator=g())
    assert torch.equal(bs, again)  # eta = 0 and a seeded generator: reproducible
    # every stack of a generate call runs with layers.inference_kernels on (all-valid masks dropped)
    from emodiffusion.models import layers

    states, key_padding = [], layers._SkipStack._key_padding
    monkeypatch.setattr(layers._SkipStack, "_key_padding",
                        lambda self, m: states.append(layers._GENERATING.get()) or key_padding(self, m))
    model.generate(audio, generator=g())
    assert states and all(states) and not layers._GENERATING.get()
    monkeypatch.undo()
    # generation runs in eval mode whatever the modules' modes, and gives each its own mode back
    # (a model with dropout: in train mode its outputs would differ)
    cfg.denoiser.transformer = TransformerConfig(layers=3, heads=2, ff_dim=32, dropout=0.3)
    torch.manual_seed(0)
    model = EmoDiffusion(cfg)
    bs, _ = model.generate(audio, torch.tensor([640 * 8, 640 * 5]), generator=g())
    model.train()
    model.vae.eval()
    before = {name: m.training for name, m in model.named_modules()}
    in_train, _ = model.generate(audio, torch.tensor([640 * 8, 640 * 5]), generator=g())
    assert torch.equal(in_train, bs)
    assert {name: m.training for name, m in model.named_modules()} == before
    norm = LatentNormalizer(1, 4)
    z = torch.randn(100, 1, 4) * 3 + 2
    norm.fit(z)
    zn = norm.normalize(z)
    assert abs(zn.mean().item()) < 1e-5 and zn.std().item() == pytest.approx(1.0, rel=1e-3)
    assert torch.allclose(norm.denormalize(zn), z, atol=1e-5)


def _reference_forward(den, z_t, t, audio, audio_mask, emotion=None, intensity=None):
    """The denoiser as first written: the audio recomputed inside the call, the mask always passed."""
    B = z_t.shape[0]
    prefix = [den.latent_proj(z_t), den.timestep(t)]
    if den.emotion is not None:
        prefix.append(den.emotion(torch.full((B,), -1) if emotion is None else emotion, intensity))
    prefix = torch.cat(prefix, dim=1)
    tokens = den.audio_proj(audio)
    if den.cfg.fusion == "concat":
        mask = torch.cat([audio_mask.new_ones(B, prefix.shape[1]), audio_mask], dim=1)
        h = den.transformer(den.pos(torch.cat([prefix, tokens], dim=1)), mask)
    else:
        h = den.transformer(den.pos(prefix), den.pos(tokens), None, audio_mask)
    return den.output_proj(h[:, :den.latent_tokens])


@pytest.mark.parametrize("fusion", ["concat", "cross"])
@pytest.mark.parametrize("padded", [False, True])
def test_prepared_audio_reused_across_steps_equals_the_reference(fusion, padded):
    torch.manual_seed(0)
    den = make(fusion, emotion=True, n=2).eval()
    audio = torch.randn(3, 7, 12)
    mask = torch.ones(3, 7, dtype=torch.bool)
    if padded:
        mask[1, 4:] = False
    prepared = den.prepare(audio, mask)
    emo, inten = torch.tensor([2, -1, 5]), torch.tensor([0.5, 0.0, 1.0])
    with torch.no_grad():
        for step in (900, 500, 10):  # one preparation, several steps
            z, t = torch.randn(3, 2, 16), torch.full((3,), step)
            ref = _reference_forward(den, z, t, audio, mask, emo, inten)
            assert torch.equal(den.denoise(z, t, prepared, emo, inten), ref)  # bit for bit: same kernels
            guided = den.guided(z, t, prepared, None, emo, inten, scale=2.0)
            null = _reference_forward(den, z, t, audio, mask, torch.full((3,), -1), inten)
            assert torch.allclose(guided, null + 2.0 * (ref - null), atol=1e-5)


@pytest.mark.parametrize("attention", ["joint", "audio_only"])
def test_generating_shortcuts_leave_the_denoiser_output_as_it_was(attention):
    """Inside inference_kernels (the kept rows of the last block, the dropped all-valid mask) the
    uncached denoiser gives what it gives outside, padded or not, with an emotion and guidance."""
    from emodiffusion.models.layers import inference_kernels

    torch.manual_seed(0)
    den = LatentDenoiser(4, 16, 12, DenoiserConfig(transformer=TransformerConfig(layers=5, heads=2, ff_dim=32, dropout=0.0),
                                                   emotion_conditioning=True, audio_attention=attention)).eval()
    z, t = torch.randn(3, 4, 16), torch.tensor([900, 500, 10])
    audio = torch.randn(3, 7, 12)
    emotion, intensity = torch.tensor([2, -1, 5]), torch.tensor([1.0, 0.5, 0.3])
    for mask in (None, torch.tensor([[True] * 7, [True] * 4 + [False] * 3, [True] * 6 + [False]])):
        with torch.no_grad():
            prepared = den.prepare(audio, mask, cached=False)
            outside = den.guided(z, t, prepared, None, emotion, intensity, 3.0)
            with inference_kernels():
                inside = den.guided(z, t, den.prepare(audio, mask, cached=False), None, emotion, intensity, 3.0)
        assert torch.allclose(inside, outside, atol=1e-5), (attention, mask is None, float((inside - outside).abs().max()))
