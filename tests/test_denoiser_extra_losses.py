"""The denoiser stage's two losses beyond the paper: the decoded-motion loss (lambda_rec) and the
audio-motion loss (lambda_audio_motion). Both default to 0 (the paper's losses only)."""

from pathlib import Path

import pytest
import torch

from emodiffusion.models.config import ConfigError
from emodiffusion.models.emodiffusion import EmoDiffusion, load_emodiffusion
from emodiffusion.train import run_training
from emodiffusion.train.config import load_run_config
from emodiffusion.train.stages import DenoiserLoss

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "configs" / "tiny-test.json"


def _model(prediction="sample") -> EmoDiffusion:
    run = load_run_config(TINY, [f"model.diffusion.prediction={prediction}", "model.vae.vae.normalize=true"])
    torch.manual_seed(0)
    model = EmoDiffusion(run.model)
    g = torch.Generator().manual_seed(1)
    model.vae.set_channel_stats(torch.rand(2, 30, 51, generator=g))
    return model


def _batch(B=3, L=12):
    g = torch.Generator().manual_seed(2)
    lengths = torch.tensor([L, L - 3, L - 5])[:B]
    mask = torch.arange(L)[None] < lengths[:, None]
    return {"audio": torch.randn(B, L * 640, generator=g) * 0.1, "lengths": lengths, "mask": mask,
            "blendshapes": torch.rand(B, L, 51, generator=g) * mask[..., None],
            "emotion": torch.tensor([0, 3, -1])[:B], "intensity": torch.ones(B)}


def _grad_norm(module) -> float:
    return sum(float(p.grad.abs().sum()) for p in module.parameters() if p.grad is not None)


def test_decoded_motion_loss_reaches_the_denoisers_through_the_frozen_decoder():
    model = _model()
    loss = DenoiserLoss(model, lambda_lat=0.0, lambda_apt=0.0, lambda_rec=1.0).train()
    out = loss(_batch(), torch.Generator().manual_seed(0))
    assert set(out) >= {"upper/rec", "mouth/rec", "total"}
    assert torch.allclose(out["total"], out["upper/rec"] + out["mouth/rec"])
    out["total"].backward()
    for part, den in model.denoisers.items():
        assert _grad_norm(den) > 0, part
    assert all(p.grad is None for p in model.vae.parameters())  # frozen: no gradient kept


def test_decoded_motion_loss_is_the_vae_reconstruction_loss_of_the_z0_estimate():
    """With a z_0-predicting denoiser at t where the estimate is the output itself, the loss must
    equal the VAE's own reconstruction loss of the decoded estimate."""
    model = _model()
    loss = DenoiserLoss(model, lambda_lat=0.0, lambda_apt=0.0, lambda_rec=1.0)
    b = _batch()
    part = "mouth"
    z = torch.randn(3, 1, 16, generator=torch.Generator().manual_seed(3))
    t = torch.tensor([10, 500, 999])
    z_t = torch.randn(3, 1, 16)
    got = loss.decoded_motion_loss(part, z_t, t, z, model.vae.split(b["blendshapes"])[part], b["mask"])
    vae = model.vae.parts[part]
    decoded = vae.decode(model.latent_norm[part].denormalize(z), b["mask"])
    std = vae.standardize
    m = b["mask"][..., None].float()
    want = (((std(decoded) - std(model.vae.split(b["blendshapes"])[part])) ** 2) * m).sum() / (m.sum() * decoded.shape[-1])
    assert torch.allclose(got, want, atol=1e-6)


def test_audio_motion_loss_trains_the_encoder_and_a_head_only_used_in_training():
    model = _model()
    loss = DenoiserLoss(model, lambda_lat=0.0, lambda_apt=0.0, lambda_audio_motion=1.0).train()
    assert loss.audio_motion_head is not None
    b = _batch()
    out = loss(b, torch.Generator().manual_seed(0))
    # value: per-region standardised MSE over valid frames, averaged over the regions
    with torch.no_grad():
        feats, amask = model.audio_encoder.encode_frozen(b["audio"], b["lengths"] * 640, num_frames=12)
        guess = model.vae.split(loss.audio_motion_head(model.audio_encoder.project(feats, amask)))
        m = b["mask"][..., None].float()
        per = []
        for part, target in model.vae.split(b["blendshapes"]).items():
            d = (guess[part] - model.vae.parts[part].standardize(target)) ** 2
            per.append((d * m).sum() / (m.sum() * d.shape[-1]))
    assert torch.allclose(out["audio_motion"], torch.stack(per).mean(), atol=1e-6)
    out["audio_motion"].backward()
    assert _grad_norm(loss.audio_motion_head) > 0 and _grad_norm(model.audio_encoder) > 0
    assert "audio_motion_head" not in dict(model.named_children())  # never part of the exported model
    assert DenoiserLoss(model, 1.0, 0.0).audio_motion_head is None


def test_negative_weights_are_refused_with_the_key():
    with pytest.raises(ConfigError, match="train.denoiser.lambda_rec"):
        load_run_config(TINY, ["train.denoiser.lambda_rec=-1"])
    with pytest.raises(ConfigError, match="train.denoiser.lambda_audio_motion"):
        load_run_config(TINY, ["train.denoiser.lambda_audio_motion=-0.5"])


def test_a_run_with_both_losses_logs_them_and_exports_without_the_head(tiny_corpus, tmp_path):
    out = tmp_path / "run"
    assert run_training("all", TINY, [f"data.corpus={tiny_corpus}", f"train.out_dir={out}",
                                      "model.diffusion.prediction=sample", "train.denoiser.lambda_rec=1",
                                      "train.denoiser.lambda_audio_motion=1"])
    header = (out / "denoiser" / "log.csv").read_text().splitlines()[0].split(",")
    assert {"audio_motion", "upper/rec", "mouth/rec"} <= set(header)
    model = load_emodiffusion(out / "emodiffusion")
    assert not any("audio_motion_head" in k for k in model.state_dict())
    bs, _ = model.generate(torch.randn(1, 640 * 12) * 0.1, generator=torch.Generator().manual_seed(0))
    assert bs.shape == (1, 12, 51) and torch.isfinite(bs).all()
