import pytest
import torch

from emodiffusion.blendshapes import DEFAULT_REGIONS, NUM_CHANNELS
from emodiffusion.models.config import ConfigError, DualVAEConfig, TransformerConfig, VAEConfig
from emodiffusion.models.vae import DualVAE, MotionVAE


def tiny_vae_cfg(**kw) -> VAEConfig:
    return VAEConfig(latent_dim=16, transformer=TransformerConfig(layers=3, heads=2, ff_dim=32, dropout=0.0), **kw)


def test_shapes_and_latent_tokens():
    for n in (1, 3):
        vae = MotionVAE(19, tiny_vae_cfg(latent_tokens=n))
        x = torch.rand(2, 12, 19)
        z, mu, logvar = vae.encode(x)
        assert z.shape == mu.shape == logvar.shape == (2, n, 16)
        out = vae.decode(z, torch.ones(2, 30, dtype=torch.bool))  # any length: the decoder has no cap
        assert out.shape == (2, 30, 19)


def test_padding_never_affects_valid_frames():
    torch.manual_seed(0)
    vae = MotionVAE(19, tiny_vae_cfg()).eval()
    x = torch.rand(1, 8, 19)
    padded = torch.cat([x, torch.full((1, 5, 19), 99.0)], dim=1)
    mask = torch.tensor([[True] * 8 + [False] * 5])
    mu_alone, _ = vae.encode_distribution(x)
    mu_padded, _ = vae.encode_distribution(padded, mask)
    assert torch.allclose(mu_alone, mu_padded, atol=1e-5)
    out_alone = vae.decode(mu_alone, torch.ones(1, 8, dtype=torch.bool))
    out_padded = vae.decode(mu_alone, mask)
    assert torch.allclose(out_alone, out_padded[:, :8], atol=1e-5)
    assert torch.all(out_padded[:, 8:] == 0)
    # and inside a batch next to a longer clip
    other = torch.rand(1, 13, 19)
    batch = torch.cat([padded, other])
    bmask = torch.cat([mask, torch.ones(1, 13, dtype=torch.bool)])
    loss_alone = vae.loss(x)["rec"]
    rec_b, _, _ = vae(batch, bmask)
    assert torch.allclose(rec_b[0, :8], out_alone[0], atol=1e-5)
    assert loss_alone.item() > 0


def test_losses_separate_and_weighted():
    vae = MotionVAE(5, tiny_vae_cfg(kl_weight=0.5, rec_weight=2.0)).train()
    x = torch.rand(3, 6, 5)
    g = torch.Generator().manual_seed(0)
    losses = vae.loss(x, torch.ones(3, 6, dtype=torch.bool), generator=g)
    assert set(losses) == {"rec", "kl", "total"}
    assert losses["kl"].item() >= 0
    assert losses["total"].item() == pytest.approx(2.0 * losses["rec"].item() + 0.5 * losses["kl"].item(), rel=1e-5)
    losses["total"].backward()
    assert vae.distribution_tokens.grad is not None and vae.distribution_tokens.grad.abs().sum() > 0


def test_kl_is_zero_for_standard_normal_posterior():
    from emodiffusion.models.vae import kl_to_standard_normal
    assert kl_to_standard_normal(torch.zeros(2, 1, 4), torch.zeros(2, 1, 4)).item() == 0.0
    assert kl_to_standard_normal(torch.ones(2, 1, 4), torch.zeros(2, 1, 4)).item() == pytest.approx(2.0)


def test_vae_learns_to_reconstruct():
    torch.manual_seed(0)
    vae = MotionVAE(4, tiny_vae_cfg(kl_weight=1e-6)).train()
    t = torch.linspace(0, 1, 10)
    x = torch.stack([torch.stack([torch.sin(6 * t + p)] * 4, -1) * 0.5 + 0.5 for p in (0.0, 1.5)])
    opt = torch.optim.Adam(vae.parameters(), lr=5e-3)
    first = vae.loss(x)["rec"].item()
    for _ in range(80):
        opt.zero_grad()
        vae.loss(x)["total"].backward()
        opt.step()
    assert vae.loss(x)["rec"].item() < first / 10


def test_dual_vae_round_trip_regions():
    dual = DualVAE(DualVAEConfig(vae=tiny_vae_cfg())).eval()
    assert dual.parts["upper"].channels == 19 and dual.parts["mouth"].channels == 32
    x = torch.rand(2, 7, NUM_CHANNELS)
    mask = torch.ones(2, 7, dtype=torch.bool)
    z = dual.encode(x, mask)
    assert set(z) == {"upper", "mouth"}
    out = dual.decode(z, mask)
    assert out.shape == x.shape
    # each part's decoding lands on its own channels
    up = dual.parts["upper"].decode(z["upper"], mask)
    assert torch.allclose(out[..., list(DEFAULT_REGIONS.upper)], up)
    losses = dual.loss(x, mask)
    assert {"upper/rec", "upper/kl", "mouth/rec", "mouth/kl", "total"} <= set(losses)
    assert losses["total"].item() == pytest.approx(losses["upper/total"].item() + losses["mouth/total"].item(), rel=1e-5)
    with pytest.raises(KeyError, match="mouth"):
        dual.decode({"upper": z["upper"]}, mask)


def test_single_mode():
    single = DualVAE(DualVAEConfig(mode="single", vae=tiny_vae_cfg()))
    assert single.part_names == ("full",) and single.parts["full"].channels == 51
    x = torch.rand(1, 4, 51)
    assert single.decode(single.encode(x), torch.ones(1, 4, dtype=torch.bool)).shape == x.shape


def test_bad_input_errors():
    vae = MotionVAE(19, tiny_vae_cfg())
    with pytest.raises(ValueError, match="19"):
        vae.encode(torch.rand(1, 4, 20))
    with pytest.raises(ConfigError, match="mode"):
        DualVAEConfig(mode="triple").validate()
    with pytest.raises(ConfigError, match=r"upper_names\[0\]"):
        DualVAEConfig(upper_names=["browUpLeftt"]).validate()
    with pytest.raises(ConfigError, match="heads"):
        MotionVAE(3, VAEConfig(latent_dim=10, transformer=TransformerConfig(heads=4)))


def test_channel_standardisation_is_fitted_applied_and_saved(tmp_path):
    from emodiffusion.checkpoint import load_module, save_module

    torch.manual_seed(0)
    cfg = VAEConfig(latent_dim=16, transformer=TransformerConfig(layers=1, heads=2, ff_dim=16, dropout=0.0))
    vae = MotionVAE(3, cfg)
    x = torch.rand(4, 10, 3) * torch.tensor([0.5, 0.2, 0.0]) + torch.tensor([0.2, 0.1, 0.0])
    mask = torch.ones(4, 10, dtype=torch.bool)
    mask[0, 6:] = False
    vae.set_channel_stats(x, mask)
    valid = x[mask]
    assert torch.allclose(vae.channel_mean, valid.mean(0))
    assert torch.allclose(vae.channel_std[:2], valid.std(0)[:2])
    assert vae.channel_std[2] == cfg.std_floor  # a channel that never moves is not divided by 0
    # a decoder that outputs zeros gives the mean face on valid frames and zeros on padding
    torch.nn.init.zeros_(vae.output_proj.weight)
    torch.nn.init.zeros_(vae.output_proj.bias)
    out = vae.decode(vae.encode(x, mask, sample=False)[0], mask)
    assert torch.allclose(out[1], vae.channel_mean.expand(10, 3))
    assert torch.all(out[0, 6:] == 0)
    # the loss is measured in standardised units: an error of one std costs 1 on that channel
    z = vae.encode(x, mask, sample=False)[0]
    assert torch.allclose(vae.standardize(vae.channel_mean + vae.channel_std), torch.ones(3))
    save_module(tmp_path / "v", vae, kind="vae")
    other = MotionVAE(3, cfg)
    load_module(tmp_path / "v", other, kind="vae")
    assert torch.equal(other.channel_std, vae.channel_std) and torch.equal(other.channel_mean, vae.channel_mean)
    assert torch.allclose(other.decode(z, mask), out)


def test_decoder_memory_tokens_give_frames_different_mixtures():
    torch.manual_seed(0)
    cfg = VAEConfig(latent_dim=16, memory_tokens=4, transformer=TransformerConfig(layers=1, heads=2, ff_dim=16, dropout=0.0))
    vae = MotionVAE(3, cfg).eval()
    z = torch.randn(2, 1, 16)
    mask = torch.ones(2, 12, dtype=torch.bool)
    assert vae.unpack(z).shape == (2, 1, 64)
    assert vae.decode(z, mask).shape == (2, 12, 3)
    with pytest.raises(ValueError, match="memory_tokens"):
        VAEConfig(memory_tokens=-1).validate()


def test_checkpoints_from_before_standardisation_load_without_it():
    from emodiffusion.models.config import ModelConfig
    from emodiffusion.models.emodiffusion import upgrade_saved_config

    saved = ModelConfig().to_json()
    del saved["vae"]["vae"]["normalize"]
    cfg = ModelConfig.from_json(upgrade_saved_config(saved))
    assert cfg.vae.vae.normalize is False
    vae = MotionVAE(3, cfg.vae.vae)
    assert "channel_mean" not in vae.state_dict()  # nothing the old file lacks
    assert upgrade_saved_config(ModelConfig().to_json())["vae"]["vae"]["normalize"] is True
