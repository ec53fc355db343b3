import pytest
import torch

from emodiffusion.models.losses import epsilon_loss, latent_loss
from emodiffusion.schedulers import NoiseSchedule, classifier_free_guidance, make_betas
from emodiffusion.models.config import ConfigError, DiffusionConfig


@pytest.mark.parametrize("schedule", ["linear", "scaled_linear"])
def test_schedule_endpoints_and_alpha_bar(schedule):
    s = NoiseSchedule(DiffusionConfig(schedule=schedule))
    assert s.betas.shape == (1000,)
    assert s.betas[0].item() == pytest.approx(8.5e-4, rel=1e-9)
    assert s.betas[-1].item() == pytest.approx(0.012, rel=1e-9)
    assert torch.all(s.betas[1:] > s.betas[:-1])
    # alpha-bar is the cumulative product of 1 - beta
    expected = 1.0
    for i in (0, 1, 2):
        expected *= 1 - s.betas[i].item()
        assert s.alphas_cumprod[i].item() == pytest.approx(expected, rel=1e-12)
    manual = torch.ones((), dtype=torch.float64)
    for b in s.betas:
        manual = manual * (1 - b)
    assert s.alphas_cumprod[-1].item() == pytest.approx(manual.item(), rel=1e-9)


def test_linear_vs_scaled_linear_differ_in_the_middle():
    lin = make_betas(DiffusionConfig(schedule="linear"))
    sq = make_betas(DiffusionConfig(schedule="scaled_linear"))
    mid, frac = 499, 499 / 999
    assert lin[mid].item() == pytest.approx(8.5e-4 + (0.012 - 8.5e-4) * frac, rel=1e-9)
    root = 8.5e-4 ** 0.5 + (0.012 ** 0.5 - 8.5e-4 ** 0.5) * frac
    assert sq[mid].item() == pytest.approx(root ** 2, rel=1e-9)
    assert sq[mid] < lin[mid]


def test_q_sample_moments_match_closed_form():
    s = NoiseSchedule()
    g = torch.Generator().manual_seed(0)
    z0 = torch.tensor([[1.5, -2.0, 0.5]])
    for t in (10, 500, 990):
        n = 200_000
        noise = torch.randn(n, 3, generator=g)
        zt = s.q_sample(z0.expand(n, 3), torch.full((n,), t), noise)
        ab = s.alphas_cumprod[t].item()
        assert torch.allclose(zt.mean(0), z0[0] * ab ** 0.5, atol=0.01)
        assert torch.allclose(zt.var(0), torch.full((3,), 1 - ab), rtol=0.02, atol=1e-4)


def test_predict_z0_inverts_q_sample():
    s = NoiseSchedule()
    z0, noise = torch.randn(4, 1, 8), torch.randn(4, 1, 8)
    t = torch.tensor([0, 10, 500, 999])
    zt = s.q_sample(z0, t, noise)
    assert torch.allclose(s.predict_z0(zt, t, noise), z0, atol=1e-3)


def test_timestep_range_checked():
    s = NoiseSchedule()
    with pytest.raises(ValueError, match="t must be in"):
        s.q_sample(torch.zeros(1, 2), torch.tensor([1000]), torch.zeros(1, 2))


def test_ddim_timesteps():
    s = NoiseSchedule()
    ts = s.ddim_timesteps(50)
    assert len(ts) == 50 and ts[0] == 999 and ts == sorted(ts, reverse=True)
    assert all(a - b == 20 for a, b in zip(ts, ts[1:]))
    assert s.ddim_timesteps(1000) == list(range(999, -1, -1))


def _oracle(schedule, z0):
    def eps_fn(z_t, t):  # the exact noise in z_t given the true z_0
        ab = schedule.alphas_cumprod[t].to(z_t.dtype).view(-1, *([1] * (z_t.ndim - 1)))
        return (z_t - ab.sqrt() * z0) / (1 - ab).sqrt()
    return eps_fn


@pytest.mark.parametrize("schedule", ["linear", "scaled_linear"])
def test_ddim_with_perfect_oracle_recovers_z0(schedule):
    s = NoiseSchedule(DiffusionConfig(schedule=schedule))
    z0 = torch.randn(3, 1, 16, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    for eta in (0.0, 1.0):
        out = s.ddim_sample(_oracle(s, z0), z0.shape, steps=50, eta=eta,
                            generator=torch.Generator().manual_seed(2), dtype=torch.float64)
        assert torch.allclose(out, z0, atol=1e-6)


def test_ddim_eta0_is_deterministic_and_seeded():
    s = NoiseSchedule()
    def eps_fn(z_t, t):
        return 0.3 * z_t + 0.001 * t.float().view(-1, 1, 1)
    a = s.ddim_sample(eps_fn, (2, 1, 4), steps=10, generator=torch.Generator().manual_seed(5))
    b = s.ddim_sample(eps_fn, (2, 1, 4), steps=10, generator=torch.Generator().manual_seed(5))
    c = s.ddim_sample(eps_fn, (2, 1, 4), steps=10, generator=torch.Generator().manual_seed(6))
    assert torch.equal(a, b) and not torch.allclose(a, c)
    # eta = 0 from a fixed z_T: no randomness at all, whatever the generator
    zT = torch.randn(2, 1, 4)
    d = s.ddim_sample(eps_fn, zT.shape, steps=10, eta=0.0, z_T=zT, generator=torch.Generator().manual_seed(1))
    e = s.ddim_sample(eps_fn, zT.shape, steps=10, eta=0.0, z_T=zT, generator=torch.Generator().manual_seed(2))
    assert torch.equal(d, e)
    f = s.ddim_sample(eps_fn, zT.shape, steps=10, eta=1.0, z_T=zT, generator=torch.Generator().manual_seed(1))
    assert not torch.allclose(d, f)


def test_losses_and_guidance():
    assert epsilon_loss(torch.ones(2, 3), torch.zeros(2, 3)).item() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="shape"):
        epsilon_loss(torch.ones(2, 3), torch.zeros(3, 2))
    c, u = torch.tensor([2.0]), torch.tensor([1.0])
    assert classifier_free_guidance(c, u, 1.0).item() == 2.0
    assert classifier_free_guidance(c, u, 3.0).item() == 4.0


def test_config_rejects_bad_values():
    with pytest.raises(ConfigError, match="schedule"):
        DiffusionConfig(schedule="cosine").validate()
    with pytest.raises(ConfigError, match="sample_steps"):
        DiffusionConfig(sample_steps=2000).validate()


def test_ddim_clip_z0_bounds_the_estimate():
    s = NoiseSchedule()
    z0 = torch.full((2, 1, 4), 0.5, dtype=torch.float64)
    # a wide clip leaves the oracle's answer alone; a narrow one caps it
    wide = s.ddim_sample(_oracle(s, z0), z0.shape, steps=20, clip_z0=3.0, dtype=torch.float64,
                         generator=torch.Generator().manual_seed(0))
    assert torch.allclose(wide, z0, atol=1e-6)
    narrow = s.ddim_sample(_oracle(s, z0), z0.shape, steps=20, clip_z0=0.2, dtype=torch.float64,
                           generator=torch.Generator().manual_seed(0))
    assert torch.allclose(narrow, torch.full_like(z0, 0.2), atol=1e-6)
    with pytest.raises(ConfigError, match="clip_z0"):
        DiffusionConfig(clip_z0=-1.0).validate()


def test_sample_prediction_converts_to_noise_and_back():
    eps_s = NoiseSchedule(DiffusionConfig())
    z0_s = NoiseSchedule(DiffusionConfig(prediction="sample"))
    g = torch.Generator().manual_seed(0)
    z0, noise = torch.randn(4, 1, 8, generator=g), torch.randn(4, 1, 8, generator=g)
    t = torch.tensor([0, 250, 700, 999])
    z_t = eps_s.q_sample(z0, t, noise)
    # the true noise and the true z_0 are the same estimate in either parameterisation
    assert torch.allclose(z0_s.output_to_eps(z_t, t, z0), noise, atol=1e-3)
    assert torch.allclose(eps_s.output_to_z0(z_t, t, noise), z0, atol=1e-3)
    assert torch.equal(z0_s.output_to_z0(z_t, t, z0), z0) and torch.equal(eps_s.output_to_eps(z_t, t, noise), noise)
    # L_lat compares the output with what it predicts
    assert latent_loss(z0_s, z0, noise, z0) == 0 and latent_loss(eps_s, noise, noise, z0) == 0
    assert latent_loss(z0_s, noise, noise, z0) > 0
    with pytest.raises(ConfigError, match="prediction"):
        DiffusionConfig(prediction="v").validate()


# -- the DDIM step against the closed form, and the sampler against diffusers ------------------------
# abar_t = 0.2 -> abar_prev = 0.5; x = (1, -2), eps = (0.5, 0.25). By hand (30-digit decimals):
#   x0      = (x - sqrt(0.8) eps) / sqrt(0.2)                         = (1.2360679775, -4.9721359550)
#   eta = 0: sqrt(0.5) x0 + sqrt(0.5) eps                             = (1.2275854395, -3.3390543555)
#   eta = 1: sigma = sqrt(0.5 / 0.8 * (1 - 0.2 / 0.5)) = 0.6123724357;
#            sqrt(0.5) x0 + sqrt(1 - 0.5 - sigma^2) eps (+ sigma noise) = (1.0508087442, -3.4274427031)
HAND_TABLE = torch.tensor([0.9, 0.5, 0.2], dtype=torch.float64)
HAND_X = torch.tensor([1.0, -2.0], dtype=torch.float64)
HAND_EPS = torch.tensor([0.5, 0.25], dtype=torch.float64)


def test_one_ddim_step_equals_the_closed_form_worked_by_hand():
    from emodiffusion.schedulers import DDIMScheduler

    s = DDIMScheduler(HAND_TABLE, eta=0.0)
    torch.testing.assert_close(s.step(HAND_EPS, 2, 1, HAND_X), torch.tensor([1.2275854395, -3.3390543555], dtype=torch.float64),
                               rtol=0, atol=1e-9)
    # the last step returns the x_0 estimate itself
    torch.testing.assert_close(s.step(HAND_EPS, 2, None, HAND_X), torch.tensor([1.2360679775, -4.9721359550], dtype=torch.float64),
                               rtol=0, atol=1e-9)
    # a z_0-predicting model's output is the x_0 estimate: the same step from it
    x0 = torch.tensor([1.2360679775, -4.9721359550], dtype=torch.float64)
    torch.testing.assert_close(DDIMScheduler(HAND_TABLE, prediction_type="sample").step(x0, 2, 1, HAND_X),
                               torch.tensor([1.2275854395, -3.3390543555], dtype=torch.float64), rtol=0, atol=1e-9)
    noisy = DDIMScheduler(HAND_TABLE, eta=1.0)
    noise = torch.randn(2, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    out = noisy.step(HAND_EPS, 2, 1, HAND_X, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(out, torch.tensor([1.0508087442, -3.4274427031], dtype=torch.float64) + 0.6123724357 * noise,
                               rtol=0, atol=1e-9)


@pytest.mark.parametrize("spacing,steps", [("linspace", 50), ("linspace", 7), ("leading", 50), ("leading", 30),
                                           ("trailing", 50), ("trailing", 30)])
def test_timestep_spacings_are_diffusers(spacing, steps):
    diffusers = pytest.importorskip("diffusers")
    ref = diffusers.DDIMScheduler(num_train_timesteps=1000, timestep_spacing=spacing)
    ref.set_timesteps(steps)
    from emodiffusion.schedulers import timestep_schedule

    assert timestep_schedule(1000, steps, spacing) == ref.timesteps.tolist()


@pytest.mark.parametrize("eta", [0.0, 1.0])
def test_ddim_sampler_equals_diffusers_ddim(eta):
    """EmoDiffusion's schedule and spacing (strided = diffusers' trailing when T / steps is whole)."""
    diffusers = pytest.importorskip("diffusers")
    cfg = DiffusionConfig()
    ours = NoiseSchedule(cfg)
    ref = diffusers.DDIMScheduler(num_train_timesteps=cfg.train_steps, beta_start=cfg.beta_start,
                                  beta_end=cfg.beta_end, beta_schedule="scaled_linear", clip_sample=False,
                                  set_alpha_to_one=True, timestep_spacing="trailing", prediction_type="epsilon")
    ref.set_timesteps(50)
    assert ours.ddim_timesteps(50) == ref.timesteps.tolist()

    def eps_fn(x, t):
        return 0.3 * x + 0.001 * t.to(x.dtype).view(-1, 1, 1)

    x_T = torch.randn(2, 3, 4, generator=torch.Generator().manual_seed(0))
    got = ours.ddim_sample(eps_fn, x_T.shape, steps=50, eta=eta, z_T=x_T.clone(), generator=torch.Generator().manual_seed(1))
    x, g = x_T.clone(), torch.Generator().manual_seed(1)
    for t in ref.timesteps:
        x = ref.step(eps_fn(x, t.repeat(2)), t, x, eta=eta, generator=g).prev_sample
    torch.testing.assert_close(got, x, rtol=1e-4, atol=1e-4)
