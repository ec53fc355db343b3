import pytest
import torch

from emodiffusion.schedulers import NoiseSchedule
from emodiffusion.emotions import NUM_EMOTIONS
from emodiffusion.models.adapter import EmotionAdapter
from emodiffusion.models.losses import labelled_cross_entropy, upper_denoiser_loss
from emodiffusion.models.config import AdapterConfig, DenoiserConfig, TransformerConfig, VAEConfig
from emodiffusion.models.denoiser import LatentDenoiser
from emodiffusion.models.layers import freeze
from emodiffusion.models.vae import MotionVAE


TINY = TransformerConfig(layers=3, heads=2, ff_dim=32, dropout=0.0)


def tiny_adapter():
    return EmotionAdapter(19, AdapterConfig(d_model=16, transformer=TransformerConfig(layers=4, heads=4, ff_dim=32, dropout=0.0)))


def test_adapter_shape_structure_and_mask():
    torch.manual_seed(0)
    ad = tiny_adapter().eval()
    assert len(ad.encoder.input_blocks) == 2 and len(ad.encoder.output_blocks) == 2  # 4 layers, skips
    x = torch.rand(2, 10, 19)
    mask = torch.tensor([[True] * 10, [True] * 6 + [False] * 4])
    logits = ad(x, mask)
    assert logits.shape == (2, NUM_EMOTIONS)
    garbage = x.clone()
    garbage[1, 6:] = 7.0
    assert torch.allclose(ad(garbage, mask), logits, atol=1e-5)
    assert torch.allclose(ad(x[1:, :6]), logits[1:], atol=1e-5)


def test_adapter_learns_to_classify():
    torch.manual_seed(0)
    ad = tiny_adapter().train()
    # emotion k raises channel k: an easy, learnable signal
    labels = torch.arange(NUM_EMOTIONS).repeat(2)
    x = torch.rand(len(labels), 8, 19) * 0.1
    x[torch.arange(len(labels)), :, labels] += 1.0
    opt = torch.optim.Adam(ad.parameters(), lr=3e-3)
    for _ in range(50):
        opt.zero_grad()
        ad.loss(x, None, labels)["loss"].backward()
        opt.step()
    out = ad.loss(x, None, labels)
    assert out["accuracy"].item() == 1.0


def test_unlabelled_clips_are_excluded():
    logits = torch.randn(4, NUM_EMOTIONS)
    labels = torch.tensor([2, -1, 5, -1])
    full = labelled_cross_entropy(logits, labels)
    only = labelled_cross_entropy(logits[[0, 2]], labels[[0, 2]])
    assert full["count"].item() == 2
    assert full["loss"].item() == pytest.approx(only["loss"].item())
    none = labelled_cross_entropy(logits.requires_grad_(), torch.full((4,), -1))
    assert none["loss"].item() == 0.0 and none["loss"].requires_grad


def _setup(lambda_apt=10.0, labels=(3, -1)):
    torch.manual_seed(0)
    vae = freeze(MotionVAE(19, VAEConfig(latent_dim=16, transformer=TINY)))
    adapter = freeze(tiny_adapter())
    den = LatentDenoiser(1, 16, 12, DenoiserConfig(transformer=TINY)).train()
    sched = NoiseSchedule()
    z0 = torch.randn(2, 1, 16)
    g = torch.Generator().manual_seed(0)
    t, noise, zt = sched.training_targets(z0, generator=g)
    audio, mask = torch.randn(2, 6, 12), torch.ones(2, 6, dtype=torch.bool)
    eps = den(zt, t, audio, mask)
    out = upper_denoiser_loss(schedule=sched, eps_pred=eps, noise=noise, z_t=zt, t=t, upper_vae=vae, adapter=adapter,
                              mask=mask, emotion=torch.tensor(labels), lambda_apt=lambda_apt)
    return out, den, vae, adapter


def test_upper_loss_gradient_flows_only_into_the_denoiser():
    out, den, vae, adapter = _setup()
    assert out["total"].item() == pytest.approx(out["lat"].item() + 10.0 * out["apt"].item(), rel=1e-5)
    assert out["apt_count"].item() == 1
    out["total"].backward()
    assert all(p.grad is None for p in vae.parameters())
    assert all(p.grad is None for p in adapter.parameters())
    grads = [p.grad for p in den.parameters()]
    assert all(g is not None for g in grads) and sum(g.abs().sum() for g in grads) > 0


def test_apt_term_reaches_the_denoiser():
    # with lambda_lat = 0 the only gradient is L_apt's, through the frozen decoder
    torch.manual_seed(0)
    out, den, _, _ = _setup()
    den.zero_grad()
    out["apt"].backward()
    assert den.output_proj.weight.grad.abs().sum() > 0


def test_frozen_modules_required():
    vae = MotionVAE(19, VAEConfig(latent_dim=16, transformer=TINY))
    with pytest.raises(ValueError, match="upper_vae must be frozen"):
        upper_denoiser_loss(schedule=NoiseSchedule(), eps_pred=torch.zeros(1, 1, 16), noise=torch.zeros(1, 1, 16),
                            z_t=torch.zeros(1, 1, 16), t=torch.tensor([1]), upper_vae=vae, adapter=freeze(tiny_adapter()),
                            mask=torch.ones(1, 3, dtype=torch.bool), emotion=torch.tensor([1]))


def test_weighted_cross_entropy_and_alpha_bar_weighting():
    logits = torch.randn(3, NUM_EMOTIONS)
    labels = torch.tensor([1, 2, -1])
    w = torch.tensor([3.0, 1.0, 100.0])  # the unlabelled clip's weight must not count
    per = torch.nn.functional.cross_entropy(logits[:2], labels[:2], reduction="none")
    got = labelled_cross_entropy(logits, labels, w)["loss"].item()
    assert got == pytest.approx(((3 * per[0] + per[1]) / 4).item(), rel=1e-6)
    # alpha_bar: a clip at the noisiest step counts ~abar_999 / abar_0 as much as one at t = 0
    torch.manual_seed(0)
    vae = freeze(MotionVAE(19, VAEConfig(latent_dim=16, transformer=TINY)))
    adapter = freeze(tiny_adapter())
    sched = NoiseSchedule()
    z = torch.randn(2, 1, 16)
    args = dict(schedule=sched, eps_pred=torch.zeros(2, 1, 16), noise=torch.zeros(2, 1, 16), z_t=z,
                t=torch.tensor([0, 999]), upper_vae=vae, adapter=adapter, mask=torch.ones(2, 5, dtype=torch.bool),
                emotion=torch.tensor([4, 4]))
    uniform = upper_denoiser_loss(**args, apt_weighting="uniform")["apt"].item()
    weighted = upper_denoiser_loss(**args, apt_weighting="alpha_bar")["apt"].item()
    only_t0 = upper_denoiser_loss(**{**args, "emotion": torch.tensor([4, -1])}, apt_weighting="uniform")["apt"].item()
    assert weighted == pytest.approx(only_t0, rel=0.02) and uniform != pytest.approx(weighted, rel=1e-3)
    with pytest.raises(ValueError, match="apt_weighting"):
        upper_denoiser_loss(**args, apt_weighting="snr")
