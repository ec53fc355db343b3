"""DPM-Solver++ on its own: first order is DDIM (eta 0), a perfect oracle is recovered, and the
second order matches diffusers' DPMSolverMultistepScheduler when diffusers is installed."""

import pytest
import torch

from emodiffusion.schedulers import DiffusionConfig, DPMSolverPP, NoiseSchedule


def _eps_fn(z_t, t):  # a fixed nonlinear "denoiser"
    return torch.tanh(0.7 * z_t) + 0.0005 * t.to(z_t.dtype).view(-1, 1, 1)


@pytest.mark.parametrize("clip", [0.0, 1.5])
@pytest.mark.parametrize("steps", [1, 7, 20])
def test_first_order_is_ddim_eta0(steps, clip):
    s = NoiseSchedule(DiffusionConfig(clip_z0=clip))
    zT = torch.randn(2, 3, 8, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    ddim = s.ddim_sample(_eps_fn, zT.shape, steps=steps, eta=0.0, z_T=zT.clone())
    dpm1 = s.dpmpp_sample(_eps_fn, zT.shape, steps=steps, order=1, z_T=zT.clone())
    assert torch.allclose(dpm1, ddim, rtol=0, atol=1e-12)
    dpm2 = s.dpmpp_sample(_eps_fn, zT.shape, steps=steps, order=2, z_T=zT.clone())
    assert (steps <= 2) == torch.allclose(dpm2, ddim, atol=1e-9)  # 2M differs once it has a history


def test_perfect_oracle_is_recovered():
    s = NoiseSchedule()
    z0 = torch.randn(3, 1, 16, generator=torch.Generator().manual_seed(1), dtype=torch.float64)

    def oracle(z_t, t):
        return s.eps_from_z0(z_t, t, z0)
    out = s.dpmpp_sample(oracle, z0.shape, steps=10, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    assert torch.allclose(out, z0, atol=1e-9)


def test_bad_arguments_are_named():
    s = NoiseSchedule()
    with pytest.raises(ValueError, match="order"):
        DPMSolverPP(s.alphas_cumprod, order=3)
    with pytest.raises(ValueError, match="sampler must be one of ddim, dpmpp"):
        s.sample("euler", _eps_fn, (1, 1, 2))
    with pytest.raises(ValueError, match="eta"):
        s.sample("dpmpp", _eps_fn, (1, 1, 2), eta=0.5)


@pytest.mark.parametrize("steps", [5, 10, 20])
def test_matches_diffusers_dpm_solver_multistep(steps):
    diffusers = pytest.importorskip("diffusers", reason="diffusers not installed (pip install diffusers)")
    cfg = DiffusionConfig()
    s = NoiseSchedule(cfg)
    ref = diffusers.DPMSolverMultistepScheduler(
        num_train_timesteps=cfg.train_steps, beta_start=cfg.beta_start, beta_end=cfg.beta_end,
        beta_schedule=cfg.schedule, solver_order=2, prediction_type="sample", algorithm_type="dpmsolver++",
        solver_type="midpoint", timestep_spacing="trailing", final_sigmas_type="zero", lower_order_final=True)
    ref.set_timesteps(steps)
    solver = DPMSolverPP(s.alphas_cumprod, prediction_type="sample")  # the model gives x_0 itself here
    ts = solver.timesteps(steps)
    assert [int(t) for t in ref.timesteps] == ts
    z = torch.randn(2, 3, 8, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    ours, prev = z.clone(), None
    for i, t in enumerate(ts):
        x0 = torch.tanh(z)  # the same z_0 prediction fed to both at the same state
        z = ref.step(x0, int(t), z).prev_sample
        ours, prev = solver.step(torch.tanh(ours), t, ts[i + 1] if i + 1 < len(ts) else None, ours, prev), \
            (t, torch.tanh(ours))
        assert torch.allclose(ours, z, atol=1e-6), f"step {i}"
