"""The audio-aware mouth decoder (model.vae.mouth_decoder_audio, issue 12): the mouth VAE's
decoder reads each frame's audio embedding, starts as the audio-free decoder, and is trained in
the denoiser stage on the mouth denoiser's z_0 estimates while the rest of the VAE stays frozen."""

from pathlib import Path

import pytest
import torch

from emodiffusion.checkpoint import load_module
from emodiffusion.models.config import ConfigError, DualVAEConfig, TransformerConfig, VAEConfig
from emodiffusion.models.emodiffusion import EmoDiffusion, load_emodiffusion
from emodiffusion.models.vae import DualVAE, MotionVAE
from emodiffusion.train import run_training
from emodiffusion.train.config import load_run_config
from emodiffusion.train.stages import DenoiserLoss

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "configs" / "tiny-test.json"
ON = ["model.vae.mouth_decoder_audio=true", "train.denoiser.lambda_mouth_decoder=1"]


def _vae_cfg():
    return VAEConfig(latent_tokens=2, latent_dim=8, transformer=TransformerConfig(layers=1, heads=2, ff_dim=16, dropout=0.0))


def test_the_audio_input_starts_at_zero_so_the_decoder_is_the_audio_free_one():
    torch.manual_seed(0)
    plain = MotionVAE(10, _vae_cfg()).eval()
    torch.manual_seed(0)
    reading = MotionVAE(10, _vae_cfg(), audio_dim=6).eval()
    own = reading.state_dict()
    assert sorted(set(own) - set(plain.state_dict())) == ["audio_in.bias", "audio_in.weight"]
    assert all(torch.equal(v, own[k]) for k, v in plain.state_dict().items())  # same initial weights
    z, mask = torch.randn(2, 2, 8), torch.ones(2, 7, dtype=torch.bool)
    audio = torch.randn(2, 7, 6)
    assert torch.equal(reading.decode(z, mask, audio), plain.decode(z, mask))
    assert torch.equal(reading.decode(z, mask, None), plain.decode(z, mask))


def test_a_trained_audio_input_moves_the_mouth_and_padding_never_reaches_valid_frames():
    torch.manual_seed(0)
    vae = MotionVAE(10, _vae_cfg(), audio_dim=6).eval()
    torch.nn.init.normal_(vae.audio_in.weight)
    z = torch.randn(1, 2, 8)
    mask = torch.tensor([[True] * 5 + [False] * 2])
    audio = torch.randn(1, 7, 6)
    base = vae.decode(z, mask, audio)
    louder = audio.clone()
    louder[0, 2] += 3.0
    assert not torch.allclose(vae.decode(z, mask, louder)[0, 2], base[0, 2])  # frame 2 follows its audio
    padded = audio.clone()
    padded[0, 5:] = 100.0
    assert torch.equal(vae.decode(z, mask, padded), base)  # audio under padded frames changes nothing
    with pytest.raises(ValueError, match="audio must be"):
        vae.decode(z, mask, audio[:, :6])
    with pytest.raises(ValueError, match="built without audio"):
        MotionVAE(10, _vae_cfg()).decode(z, mask, audio)


def test_only_the_mouth_reads_the_audio():
    dual = DualVAE(DualVAEConfig(vae=_vae_cfg(), mouth_decoder_audio=True), audio_dim=6)
    assert dual.reads_audio("mouth") and not dual.reads_audio("upper")
    assert not DualVAE(DualVAEConfig(vae=_vae_cfg())).reads_audio("mouth")
    with pytest.raises(ValueError, match="audio_dim"):
        DualVAE(DualVAEConfig(vae=_vae_cfg(), mouth_decoder_audio=True))


def test_the_two_keys_go_together_and_name_each_other():
    with pytest.raises(ConfigError, match="train.denoiser.lambda_mouth_decoder must be > 0"):
        load_run_config(TINY, ["model.vae.mouth_decoder_audio=true"])
    with pytest.raises(ConfigError, match="model.vae.mouth_decoder_audio is false"):
        load_run_config(TINY, ["train.denoiser.lambda_mouth_decoder=1"])
    with pytest.raises(ConfigError, match="model.vae.mouth_decoder_audio: needs mode 'dual'"):
        load_run_config(TINY, ON + ["model.vae.mode=single"])
    with pytest.raises(ConfigError, match="train.denoiser.lambda_mouth_decoder"):
        load_run_config(TINY, ["train.denoiser.lambda_mouth_decoder=-1"])


def _batch(B=2, L=12):
    g = torch.Generator().manual_seed(2)
    lengths = torch.tensor([L, L - 4])[:B]
    mask = torch.arange(L)[None] < lengths[:, None]
    return {"audio": torch.randn(B, L * 640, generator=g) * 0.1, "lengths": lengths, "mask": mask,
            "blendshapes": torch.rand(B, L, 51, generator=g) * mask[..., None],
            "emotion": torch.tensor([0, -1])[:B], "intensity": torch.ones(B)}


def test_the_decoder_loss_trains_the_mouth_decoder_and_audio_encoder_and_nothing_else_of_the_vae():
    run = load_run_config(TINY, ON + ["model.diffusion.prediction=sample"])
    torch.manual_seed(0)
    model = EmoDiffusion(run.model)
    loss = DenoiserLoss(model, lambda_lat=0.0, lambda_apt=0.0, lambda_mouth_decoder=1.0).train()
    out = loss(_batch(), torch.Generator().manual_seed(0))
    assert torch.allclose(out["total"], out["mouth/decoder"])
    out["total"].backward()
    mouth = model.vae.parts["mouth"]
    assert mouth.audio_in.weight.grad is not None and float(mouth.audio_in.weight.grad.abs().sum()) > 0
    assert any(p.grad is not None for p in model.audio_encoder.parameters())
    assert all(p.grad is None for p in mouth.encoder.parameters())        # it makes the targets: frozen
    assert all(p.grad is None for p in model.vae.parts["upper"].parameters())


def test_a_run_trains_the_decoder_to_read_audio_and_generate_uses_it(tiny_corpus, tmp_path, monkeypatch):
    out = tmp_path / "run"
    assert run_training("all", TINY, [f"data.corpus={tiny_corpus}", f"train.out_dir={out}",
                                      "model.diffusion.prediction=sample", *ON])
    assert "mouth/decoder" in (out / "denoiser" / "log.csv").read_text().splitlines()[0].split(",")
    model = load_emodiffusion(out / "emodiffusion")
    stage_vae = DualVAE(model.cfg.vae, audio_dim=model.cfg.audio.out_dim)
    load_module(out / "vae" / "model", stage_vae, kind="dual_vae")
    mouth, before = model.vae.parts["mouth"], stage_vae.parts["mouth"]
    assert float(before.audio_in.weight.abs().sum()) == 0.0 and float(mouth.audio_in.weight.abs().sum()) > 0
    for name in ("encoder", "input_proj", "distribution_tokens"):  # the encoder half is the VAE stage's
        a, b = getattr(mouth, name), getattr(before, name)
        a, b = (a.state_dict(), b.state_dict()) if hasattr(a, "state_dict") else ({"p": a}, {"p": b})
        assert all(torch.equal(a[k], b[k]) for k in a), name
    assert all(torch.equal(p, q) for p, q in zip(model.vae.parts["upper"].parameters(), stage_vae.parts["upper"].parameters()))
    audio = torch.randn(1, 640 * 12) * 0.1
    g = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    bs, _ = model.generate(audio, generator=g(), temperature=0.0)
    torch.nn.init.zeros_(mouth.audio_in.weight)
    torch.nn.init.zeros_(mouth.audio_in.bias)
    silent, _ = model.generate(audio, generator=g(), temperature=0.0)
    mouth_ch = list(model.vae.regions.mouth)
    assert not torch.allclose(bs[..., mouth_ch], silent[..., mouth_ch])  # the decoder's audio input is used
    upper_ch = list(model.vae.regions.upper)
    assert torch.equal(bs[..., upper_ch], silent[..., upper_ch])
    # tools/stages_from_checkpoint.py: the trained model's VAE (audio input zeroed) and adapter as
    # stage files, from which a denoiser stage trains again (here with another front end)
    monkeypatch.syspath_prepend(str(REPO / "tools"))
    from stages_from_checkpoint import main as stages_from_checkpoint
    from emodiffusion.fileio import OutputExistsError

    re = tmp_path / "re"
    assert stages_from_checkpoint([str(out / "emodiffusion"), str(re)]) == 0
    rebuilt = DualVAE(model.cfg.vae, audio_dim=model.cfg.audio.out_dim)
    load_module(re / "vae" / "model", rebuilt, kind="dual_vae")
    saved = load_emodiffusion(out / "emodiffusion")
    for k, v in rebuilt.state_dict().items():
        want = torch.zeros_like(v) if "audio_in" in k else saved.vae.state_dict()[k]
        assert torch.equal(v, want), k
    assert float(saved.vae.parts["mouth"].audio_in.weight.abs().sum()) > 0
    with pytest.raises(OutputExistsError, match="--force"):
        stages_from_checkpoint([str(out / "emodiffusion"), str(re)])
    assert run_training("denoiser", TINY, [f"data.corpus={tiny_corpus}", f"train.out_dir={re}",
                                           "model.diffusion.prediction=sample", "model.audio.mel_norm=window_mean", *ON])
    retrained = load_emodiffusion(re / "emodiffusion")
    assert retrained.cfg.audio.mel_norm == "window_mean"
    assert all(torch.equal(p, q) for p, q in zip(retrained.vae.parts["upper"].parameters(), saved.vae.parts["upper"].parameters()))
