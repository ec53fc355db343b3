"""The four trained baselines: configs, masks, overfitting, determinism, checkpoints."""

from __future__ import annotations

import json
import math

import pytest
import torch

from emodiffusion.checkpoint import CheckpointError
from emodiffusion.models.baselines.common import RawDiffusion, RawDiffusionConfig
from emodiffusion.schedulers import cosine_alphas_cumprod
from emodiffusion.models.baselines.faceformer import periodic_bias, periodic_bias_row
from emodiffusion.models.baselines.registry import BASELINES, build_baseline, load_baseline, save_baseline
from emodiffusion.models.config import AudioEncoderConfig, ConfigError, TransformerConfig

SPF = 640  # samples per frame at 16 kHz, 25 fps
TINY_AUDIO = dict(out_dim=16, n_mels=20, transformer=dict(layers=1, heads=2, ff_dim=32, dropout=0.0))
TINY_DIFFUSION = dict(train_steps=100, sample_steps=4)
TINY = {
    "faceformer": dict(d_model=16, layers=1, heads=2, ff_dim=32),
    "mdm": dict(d_model=16, layers=2, heads=2, ff_dim=32, diffusion=TINY_DIFFUSION),
    "facediffuser": dict(d_model=16, gru_layers=2, diffusion=TINY_DIFFUSION),
    "codetalker": dict(d_model=16, parts=2, codebook_size=16, vq_layers=1, predictor_layers=1, heads=2, ff_dim=32),
}
NAMES = list(BASELINES)
STOCHASTIC = {"mdm", "facediffuser"}


def tiny_config(name: str, **changes):
    cfg_cls, _ = BASELINES[name]
    return cfg_cls.from_json({"audio": TINY_AUDIO, **TINY[name], **changes})


def tiny_model(name: str, seed: int = 0, **changes):
    torch.manual_seed(seed)
    return build_baseline(name, tiny_config(name, **changes))


def make_batch(lengths=(20, 13), seed: int = 0, pad_value: float = 0.0, smooth: bool = False) -> dict:
    """A batch as collate_clips gives it; the padding holds ``pad_value`` (0 = what collate writes)."""
    g = torch.Generator().manual_seed(seed)
    L = max(lengths)
    B = len(lengths)
    mask = torch.arange(L)[None] < torch.tensor(lengths)[:, None]
    audio = 0.1 * torch.randn(B, L * SPF, generator=g)
    frames = torch.rand(B, L, 51, generator=g)
    if smooth:  # motion-like: slow per-channel oscillations (i.i.d. noise has nothing to learn)
        t, c = torch.arange(L)[None, :, None].float(), torch.arange(51)[None, None, :].float()
        frames = (0.5 + 0.4 * torch.sin(2 * math.pi * t / 12 + 0.7 * c)).expand(B, L, 51)
    sample_mask = torch.arange(L * SPF)[None] < (torch.tensor(lengths) * SPF)[:, None]
    audio = torch.where(sample_mask, audio, torch.full_like(audio, pad_value))
    frames = torch.where(mask[..., None], frames, torch.full_like(frames, pad_value))
    return {"audio": audio, "blendshapes": frames, "mask": mask, "lengths": torch.tensor(lengths),
            "emotion": torch.zeros(B, dtype=torch.long), "intensity": torch.ones(B)}


def loss_at(model, batch, seed: int = 123) -> float:
    model.eval()
    with torch.no_grad():
        return float(model(batch, torch.Generator().manual_seed(seed))["total"])


# -- configs ------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_config_json_round_trip_and_unknown_keys(name):
    cfg = tiny_config(name)
    text = json.dumps(cfg.to_json())
    again = type(cfg).from_json(json.loads(text))
    assert again == cfg and again.to_json() == cfg.to_json()
    assert again.audio.out_dim == 16  # the nested audio config came back as a dataclass
    with pytest.raises(ConfigError, match="bogus"):
        type(cfg).from_json({**cfg.to_json(), "bogus": 1})
    with pytest.raises(ConfigError, match=r"audio: unknown key\(s\) n_mel\b"):
        type(cfg).from_json({**cfg.to_json(), "audio": {"n_mel": 20}})
    with pytest.raises(ConfigError, match="d_model"):
        type(cfg).from_json({**cfg.to_json(), "d_model": 0})


def test_config_values_are_checked():
    with pytest.raises(ConfigError, match="sample_steps"):
        tiny_config("mdm", diffusion={"train_steps": 10, "sample_steps": 11})
    with pytest.raises(ConfigError, match="sampler"):
        tiny_config("facediffuser", diffusion={"sampler": "euler"})
    with pytest.raises(ConfigError, match="parts"):
        tiny_config("codetalker", parts=3)
    with pytest.raises(ConfigError, match="guidance"):
        tiny_config("mdm", guidance_scale=2.5)


def test_baselines_use_the_given_audio_front_end():
    audio = AudioEncoderConfig(out_dim=16, n_mels=24, transformer=TransformerConfig(layers=1, heads=2, ff_dim=32))
    for name in NAMES:
        cfg_cls, _ = BASELINES[name]
        model = build_baseline(name, cfg_cls(audio=audio, **{k: v for k, v in TINY[name].items() if k != "diffusion"}))
        assert model.audio_encoder.cfg == audio
        assert model.audio_encoder.frozen_dim == 24 * audio.sub_frames


# -- shapes and masks ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_padding_content_does_not_change_the_loss(name):
    model = tiny_model(name)
    for stage in model.stages:
        model.trainable(stage)
        clean = loss_at(model, make_batch(pad_value=0.0))
        noisy = loss_at(model, make_batch(pad_value=7.0))
        assert clean == pytest.approx(noisy, rel=1e-5, abs=1e-6), stage


@pytest.mark.parametrize("name", NAMES)
def test_generate_shapes_and_padding_independence(name):
    model = tiny_model(name)
    batch = make_batch((20, 13))
    gen = torch.Generator().manual_seed(0)
    out, mask = model.generate(batch["audio"], batch["lengths"] * SPF, generator=gen)
    assert out.shape == (2, 20, 51) and mask.sum(1).tolist() == [20, 13]
    assert torch.isfinite(out).all() and (out[1, 13:] == 0).all()
    if name in STOCHASTIC:
        # the noise differs with the batch shape; the denoiser itself must ignore padding
        enc = model.audio_encoder
        cond, m = enc(batch["audio"], batch["lengths"] * SPF)
        x_t = torch.randn(2, 20, 51)
        t = torch.tensor([50, 50])
        both = model.denoise(x_t, t, cond, m)
        alone_cond, alone_m = enc(batch["audio"][1:, :13 * SPF])
        alone = model.denoise(x_t[1:, :13], t[1:], alone_cond, alone_m)
    else:
        both = out
        alone, _ = model.generate(batch["audio"][1:, :13 * SPF], generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(both[1, :13], alone[0], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("autoregressive", [True, False])
def test_faceformer_causality_and_no_length_cap(autoregressive):
    model = tiny_model("faceformer", autoregressive=autoregressive).eval()
    g = torch.Generator().manual_seed(1)
    cond, frames = torch.randn(1, 30, 16, generator=g), torch.rand(1, 30, 51, generator=g)
    mask = torch.ones(1, 30, dtype=torch.bool)
    later = cond.clone()
    later[:, 20:] = torch.randn(1, 10, 16, generator=g)
    with torch.no_grad():
        a = model.predict_frames(cond, mask, frames if autoregressive else None)
        b = model.predict_frames(later, mask, frames if autoregressive else None)
    assert not torch.allclose(a[:, 20:], b[:, 20:])
    if autoregressive:
        torch.testing.assert_close(a[:, :20], b[:, :20])  # the decoder never looks ahead
        # the roll-out is the teacher-forced pass fed with its own outputs
        rolled = model._rollout(cond, mask)
        with torch.no_grad():
            forced = model.predict_frames(cond, mask, rolled)
        torch.testing.assert_close(rolled, forced, rtol=1e-4, atol=1e-5)
    else:
        assert not torch.allclose(a[:, :20], b[:, :20])  # two-sided attention
        # masks are built for the actual length: far beyond FaceFormer's 600-frame cap
        long, mask = model.generate(0.1 * torch.randn(1, 650 * SPF))
        assert long.shape == (1, 650, 51) and torch.isfinite(long).all()


def test_periodic_bias():
    bias = periodic_bias(6, heads=2, period=2, causal=True)
    assert bias.shape == (2, 6, 6)
    assert torch.isinf(bias[:, 0, 1:]).all() and (bias[:, 5, 4:] == 0).all()
    assert bias[0, 5, 0] == pytest.approx(-(2 ** -4) * 2)  # slope 2^-4 for head 0 of 2, floor(5 / 2) = 2
    for t in range(6):  # the roll-out's one-row version agrees with the full mask
        torch.testing.assert_close(periodic_bias_row(t, 2, 2), bias[:, t:t + 1, :t + 1])
    two_sided = periodic_bias(6, heads=2, period=2, causal=False)
    torch.testing.assert_close(two_sided, two_sided.transpose(1, 2))


# -- training -----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_loss_decreases_when_overfitting_one_batch(name):
    model = tiny_model(name)
    batch = make_batch((16, 11), smooth=True)
    for stage in model.stages:
        trainable = model.trainable(stage)
        before = loss_at(model, batch)
        opt = torch.optim.Adam([p for p in trainable.parameters() if p.requires_grad], lr=1e-2)
        g = torch.Generator().manual_seed(0)
        model.train()
        for _ in range(30):
            loss = model(batch, g)["total"]
            opt.zero_grad()
            loss.backward()
            opt.step()
        after = loss_at(model, batch)
        assert after < 0.5 * before, (stage, before, after)


def test_codetalker_predictor_stage_keeps_the_codebook_frozen():
    model = tiny_model("codetalker")
    vq_before = {k: v.clone() for k, v in model.vq.state_dict().items()}
    trainable = model.trainable("predictor")
    assert not any(p.requires_grad for p in model.vq.parameters())
    opt = torch.optim.Adam([p for p in trainable.parameters() if p.requires_grad], lr=1e-2)
    batch = make_batch()
    for _ in range(3):
        losses = model(batch, None)
        opt.zero_grad()
        losses["total"].backward()
        opt.step()
    assert {"code_ce", "code_accuracy", "feature", "motion"} <= set(losses)
    for k, v in model.vq.state_dict().items():
        assert torch.equal(v, vq_before[k]), k
    assert any(p.requires_grad for p in model.trainable("vq").parameters())


# -- determinism and checkpoints ----------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_generate_is_deterministic_for_a_seed(name):
    model = tiny_model(name)
    audio = make_batch((12,))["audio"]
    a, _ = model.generate(audio, generator=torch.Generator().manual_seed(5))
    b, _ = model.generate(audio, generator=torch.Generator().manual_seed(5))
    c, _ = model.generate(audio, generator=torch.Generator().manual_seed(6))
    assert torch.equal(a, b)
    assert (not torch.allclose(a, c)) == (name in STOCHASTIC)


@pytest.mark.parametrize("name", NAMES)
def test_save_load_round_trip(name, tmp_path):
    model = tiny_model(name)
    path = save_baseline(tmp_path / name, model)
    loaded = load_baseline(path)
    assert type(loaded) is type(model) and loaded.cfg == model.cfg
    audio = make_batch((12,))["audio"]
    a, _ = model.generate(audio, generator=torch.Generator().manual_seed(3))
    b, _ = loaded.generate(audio, generator=torch.Generator().manual_seed(3))
    assert torch.equal(a, b)
    with pytest.raises(FileExistsError):
        save_baseline(tmp_path / name, model)


def test_load_refuses_wrong_kinds_and_bad_configs(tmp_path):
    from emodiffusion.checkpoint import save_module

    model = tiny_model("faceformer")
    save_module(tmp_path / "other", model, kind="emodiffusion", config=model.cfg.to_json())
    # the message's own words (the temporary folder is named after this test and holds "kind")
    with pytest.raises(CheckpointError, match=r"field 'kind' is 'emodiffusion'; expected one of baseline/faceformer"):
        load_baseline(tmp_path / "other")
    save_module(tmp_path / "typo", model, kind="baseline/faceformer", config={**model.cfg.to_json(), "layerz": 2})
    with pytest.raises(CheckpointError, match="layerz"):
        load_baseline(tmp_path / "typo")
    save_module(tmp_path / "shape", model, kind="baseline/faceformer", config={**model.cfg.to_json(), "layers": 2})
    with pytest.raises(CheckpointError, match="missing keys"):
        load_baseline(tmp_path / "shape")


# -- the cosine schedule ------------------------------------------------------------------------
def test_cosine_schedule_and_samplers():
    abar = cosine_alphas_cumprod(1000)
    assert abar[0] > 0.999 and abar[-1] < 1e-4 and (abar[1:] < abar[:-1]).all()
    diff = RawDiffusion(RawDiffusionConfig(train_steps=100, sample_steps=10))
    ts = diff.timesteps(None)
    assert ts[0] == 99 and ts[-1] == 0 and len(ts) == 10 and ts == sorted(ts, reverse=True)
    target = torch.linspace(-1, 1, 2 * 5 * 3).view(2, 5, 3)
    # an oracle x0 predictor lands exactly on x0 with either sampler
    for sampler in ("ddim", "ddpm"):
        d = RawDiffusion(RawDiffusionConfig(train_steps=100, sample_steps=10, sampler=sampler))
        seen = []

        def oracle(x_t, t):
            seen.append(x_t.clone())
            return target
        out = d.sample(oracle, target.shape, generator=torch.Generator().manual_seed(0))
        torch.testing.assert_close(out, target)
        # x_t approaches x0 along the way (it starts as pure noise)
        assert (seen[-1] - target).abs().mean() < 0.2 * (seen[0] - target).abs().mean()
    with pytest.raises(ValueError, match="sampling steps"):
        diff.timesteps(101)


def test_codetalker_codebook_starts_from_latents_and_restarts_dead_codes():
    model = tiny_model("codetalker").train()
    model.trainable("vq")
    batch = make_batch((20, 13))
    assert not bool(model.vq.initialized)
    first = model(batch, torch.Generator().manual_seed(0))
    assert bool(model.vq.initialized)
    assert first["perplexity"] > 4  # random latents as codes: many are used at once (16 codes)
    weight = model.vq.codebook.weight.detach().clone()
    model.vq.usage[3] = 0.0  # pretend code 3 has not been used for a long time
    model(batch, torch.Generator().manual_seed(1))
    changed = (model.vq.codebook.weight.detach() != weight).any(1)
    assert changed.tolist() == [i == 3 for i in range(16)]
    model.eval()
    weight = model.vq.codebook.weight.detach().clone()
    model.vq.usage[5] = 0.0
    model(batch, None)  # evaluation never touches the codebook
    assert torch.equal(model.vq.codebook.weight.detach(), weight)


def _old_raw_diffusion_sample(abar, cfg, x0_fn, shape, steps, generator):
    """The baselines' own sampler before they moved onto schedulers.DDIMScheduler (the reference)."""
    x = torch.randn(shape, generator=generator)
    T = cfg.train_steps
    ts = sorted({int(round(v)) for v in torch.linspace(0, T - 1, steps).tolist()}, reverse=True)
    for i, t in enumerate(ts):
        x0 = x0_fn(x, torch.full((shape[0],), t, dtype=torch.long))
        a_t = float(abar[t])
        a_prev = float(abar[ts[i + 1]]) if i + 1 < len(ts) else 1.0
        if i + 1 == len(ts):
            return x0
        if cfg.sampler == "ddpm":
            beta = 1 - a_t / a_prev
            sigma = (beta * (1 - a_prev) / (1 - a_t)) ** 0.5
            x = a_prev ** 0.5 * beta / (1 - a_t) * x0 + (1 - beta) ** 0.5 * (1 - a_prev) / (1 - a_t) * x
        else:
            eps = (x - a_t ** 0.5 * x0) / (1 - a_t) ** 0.5
            sigma = cfg.eta * ((1 - a_prev) / (1 - a_t) * (1 - a_t / a_prev)) ** 0.5
            x = a_prev ** 0.5 * x0 + max(1 - a_prev - sigma ** 2, 0.0) ** 0.5 * eps
        if sigma > 0:
            x = x + sigma * torch.randn(x.shape, generator=generator)
    return x


@pytest.mark.parametrize("sampler,eta,steps", [("ddim", 0.0, 10), ("ddim", 0.5, 7), ("ddpm", 0.0, 10), ("ddpm", 0.0, 100)])
def test_baselines_sample_bit_for_bit_as_with_their_old_sampler(sampler, eta, steps):
    cfg = RawDiffusionConfig(train_steps=100, sample_steps=steps, sampler=sampler, eta=eta)
    d = RawDiffusion(cfg)
    w = torch.randn(3, 3, generator=torch.Generator().manual_seed(9))

    def x0_fn(x_t, t):  # some x0 estimate that depends on x_t and t
        return torch.tanh(x_t @ w) * (1 - t.float().view(-1, 1, 1) / 200)

    new = d.sample(x0_fn, (2, 5, 3), generator=torch.Generator().manual_seed(4))
    old = _old_raw_diffusion_sample(d.alphas_cumprod, cfg, x0_fn, (2, 5, 3), steps, torch.Generator().manual_seed(4))
    assert torch.equal(new, old)
