"""DDPM noise schedule, the training targets and loss, and the DDIM and DPM-Solver++ samplers, for latents z.

Closed forms used throughout (abar_t = prod_{s<=t} (1 - beta_s)):
    q(z_t | z_0) = N(sqrt(abar_t) z_0, (1 - abar_t) I)
    z_0 estimate  = (z_t - sqrt(1 - abar_t) eps) / sqrt(abar_t)
Steps are 0-based: t = 0 is the least noisy, t = train_steps - 1 the most.
"""

from __future__ import annotations

import math
from typing import Callable

import torch

from emodiffusion.models.config import DiffusionConfig

EpsFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (z_t [B, ...], t [B]) -> eps


def make_betas(cfg: DiffusionConfig) -> torch.Tensor:
    """``linear``: beta linear in t; ``scaled_linear``: sqrt(beta) linear in t (diffusers, MLD)."""
    if cfg.schedule == "linear":
        return torch.linspace(cfg.beta_start, cfg.beta_end, cfg.train_steps, dtype=torch.float64)
    return torch.linspace(cfg.beta_start ** 0.5, cfg.beta_end ** 0.5, cfg.train_steps, dtype=torch.float64) ** 2


class NoiseSchedule:
    """The schedule's tables (float64 on the CPU, cast to the input's dtype/device on use)."""

    def __init__(self, cfg: DiffusionConfig | None = None):
        self.cfg = cfg or DiffusionConfig()
        self.cfg.validate()
        self.betas = make_betas(self.cfg)
        self.alphas = 1.0 - self.betas
        self.alphas_cumprod = torch.cumprod(self.alphas, dim=0)

    @property
    def num_steps(self) -> int:
        return self.cfg.train_steps

    def _gather(self, table: torch.Tensor, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """table[t] shaped to broadcast against ``like`` [B, ...]."""
        if t.ndim != 1 or t.shape[0] != like.shape[0]:
            raise ValueError(f"t must be [batch={like.shape[0]}], got {list(t.shape)}")
        if int(t.min()) < 0 or int(t.max()) >= self.num_steps:
            raise ValueError(f"t must be in [0, {self.num_steps - 1}], got {int(t.min())}..{int(t.max())}")
        vals = table.to(like.device)[t.to(like.device).long()].to(like.dtype)
        return vals.view(-1, *([1] * (like.ndim - 1)))

    def sample_timesteps(self, batch: int, *, generator: torch.Generator | None = None, device=None) -> torch.Tensor:
        return torch.randint(0, self.num_steps, (batch,), generator=generator, device=device)

    def q_sample(self, z0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """A draw of z_t ~ q(z_t | z_0) for the given noise."""
        ab = self._gather(self.alphas_cumprod, t, z0)
        return ab.sqrt() * z0 + (1.0 - ab).sqrt() * noise

    def predict_z0(self, z_t: torch.Tensor, t: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        """The estimate of z_0 from z_t and a noise prediction (differentiable in eps)."""
        ab = self._gather(self.alphas_cumprod, t, z_t)
        return (z_t - (1.0 - ab).sqrt() * eps) / ab.sqrt()

    def eps_from_z0(self, z_t: torch.Tensor, t: torch.Tensor, z0: torch.Tensor) -> torch.Tensor:
        """The noise implied by z_t and a z_0 estimate."""
        ab = self._gather(self.alphas_cumprod, t, z_t)
        return (z_t - ab.sqrt() * z0) / (1.0 - ab).sqrt()

    def output_to_z0(self, z_t: torch.Tensor, t: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
        """The denoiser's z_0 estimate from its output (``cfg.prediction`` says what it predicts)."""
        return out if self.cfg.prediction == "sample" else self.predict_z0(z_t, t, out)

    def output_to_eps(self, z_t: torch.Tensor, t: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
        """The denoiser's noise estimate from its output (what DDIM steps with)."""
        return self.eps_from_z0(z_t, t, out) if self.cfg.prediction == "sample" else out

    def lat_loss(self, out: torch.Tensor, noise: torch.Tensor, z0: torch.Tensor | None) -> torch.Tensor:
        """L_lat: the MSE of the denoiser's output against what it predicts (noise, or z_0, which "sample" needs)."""
        return epsilon_loss(out, z0 if self.cfg.prediction == "sample" else noise)

    def training_targets(self, z0: torch.Tensor, *, generator: torch.Generator | None = None):
        """(t, noise, z_t) for one training step: t uniform over all steps, noise ~ N(0, I)."""
        t = self.sample_timesteps(z0.shape[0], generator=generator, device=z0.device)
        noise = torch.randn(z0.shape, generator=generator, device=z0.device, dtype=z0.dtype)
        return t, noise, self.q_sample(z0, t, noise)

    def ddim_timesteps(self, steps: int | None = None) -> list[int]:
        """The descending steps a DDIM run visits: evenly spaced ("leading"), from T - 1 - offset."""
        steps = steps or self.cfg.sample_steps
        if not 1 <= steps <= self.num_steps:
            raise ValueError(f"DDIM steps must be in [1, {self.num_steps}], got {steps}")
        ratio = self.num_steps // steps
        offset = self.num_steps - 1 - (steps - 1) * ratio  # start at the noisiest step
        return [offset + i * ratio for i in range(steps)][::-1]

    @torch.no_grad()
    def ddim_sample(self, eps_fn: EpsFn, shape: tuple[int, ...], *, steps: int | None = None,
                    eta: float | None = None, generator: torch.Generator | None = None,
                    device=None, dtype=torch.float32, z_T: torch.Tensor | None = None,
                    clip_z0: float | None = None) -> torch.Tensor:
        """Run DDIM from pure noise (or ``z_T``) to z_0.

        ``eps_fn(z_t, t)`` predicts the noise; eta = 0 is deterministic given the starting noise,
        eta = 1 matches DDPM's variance. ``clip_z0`` (0 / None = off) clamps each z_0 estimate to
        [-c, c] and re-derives the noise from it. All randomness comes from ``generator``.
        """
        eta = self.cfg.eta if eta is None else eta
        clip_z0 = self.cfg.clip_z0 if clip_z0 is None else clip_z0
        if eta < 0:
            raise ValueError(f"eta must be >= 0, got {eta}")
        z = z_T if z_T is not None else torch.randn(shape, generator=generator, device=device, dtype=dtype)
        ts = self.ddim_timesteps(steps)
        abar = self.alphas_cumprod
        for i, t in enumerate(ts):
            t_batch = torch.full((z.shape[0],), t, device=z.device, dtype=torch.long)
            eps = eps_fn(z, t_batch)
            a_t = float(abar[t])
            a_prev = float(abar[ts[i + 1]]) if i + 1 < len(ts) else 1.0
            z0_hat = (z - (1 - a_t) ** 0.5 * eps) / a_t ** 0.5
            if clip_z0:  # keep the z_0 estimate in the range the (normalised) latents occupy
                z0_hat = z0_hat.clamp(-clip_z0, clip_z0)
                eps = (z - a_t ** 0.5 * z0_hat) / (1 - a_t) ** 0.5
            sigma = eta * ((1 - a_prev) / (1 - a_t) * (1 - a_t / a_prev)) ** 0.5
            direction = max(1 - a_prev - sigma ** 2, 0.0) ** 0.5 * eps
            z = a_prev ** 0.5 * z0_hat + direction
            if sigma > 0:
                z = z + sigma * torch.randn(z.shape, generator=generator, device=z.device, dtype=z.dtype)
        return z


SAMPLERS = ("ddim", "dpmpp")  # ddim: DDIM (eta from the config); dpmpp: DPM-Solver++(2M)


class DPMSolverPP:
    """DPM-Solver++ (Lu et al. 2022), multistep, in data (z_0) prediction; order 1 or 2 ("2M").

    Pure: ``step`` maps (z at step i, the z_0 estimate there, the previous estimate) to z at step
    i + 1, with no state kept. It visits the same timesteps as DDIM and ends at abar = 1; the first
    and the last step are first order (the last has h = infinity), and first order is DDIM with
    eta = 0. With alpha = sqrt(abar), sigma = sqrt(1 - abar), lambda = log(alpha / sigma),
    h = lambda_next - lambda_i:
        z_next = (sigma_next / sigma_i) z - alpha_next (exp(-h) - 1) D
    with D = z0_i (order 1) or (1 + 1/(2r)) z0_i - 1/(2r) z0_prev, r = h_prev / h (order 2).
    """

    def __init__(self, schedule: NoiseSchedule, steps: int | None = None, order: int = 2):
        if order not in (1, 2):
            raise ValueError(f"DPM-Solver++ order must be 1 or 2, got {order}")
        self.order = order
        self.timesteps = schedule.ddim_timesteps(steps)
        abar = [float(schedule.alphas_cumprod[t]) for t in self.timesteps] + [1.0]
        self.alpha = [a ** 0.5 for a in abar]
        self.sigma = [(1.0 - a) ** 0.5 for a in abar]

    def _lambda(self, i: int) -> float:
        return math.log(self.alpha[i] / self.sigma[i]) if self.sigma[i] > 0 else math.inf

    def step(self, i: int, z: torch.Tensor, z0: torch.Tensor, z0_prev: torch.Tensor | None = None) -> torch.Tensor:
        if not 0 <= i < len(self.timesteps):
            raise ValueError(f"step index must be in [0, {len(self.timesteps) - 1}], got {i}")
        if self.sigma[i + 1] == 0:  # the last step lands on the estimate itself
            return z0
        h = self._lambda(i + 1) - self._lambda(i)
        d = z0
        if self.order == 2 and i > 0 and z0_prev is not None:
            r = (self._lambda(i) - self._lambda(i - 1)) / h
            d = (1 + 1 / (2 * r)) * z0 - (1 / (2 * r)) * z0_prev
        return (self.sigma[i + 1] / self.sigma[i]) * z - self.alpha[i + 1] * math.expm1(-h) * d


@torch.no_grad()
def dpmpp_sample(schedule: NoiseSchedule, eps_fn: EpsFn, shape: tuple[int, ...], *, steps: int | None = None,
                 order: int = 2, generator: torch.Generator | None = None, device=None, dtype=torch.float32,
                 z_T: torch.Tensor | None = None, clip_z0: float | None = None) -> torch.Tensor:
    """DPM-Solver++ from pure noise (or ``z_T``) to z_0: the same interface as ``ddim_sample``
    (eps_fn predicts the noise; ``clip_z0`` clamps each z_0 estimate as DDIM does)."""
    clip_z0 = schedule.cfg.clip_z0 if clip_z0 is None else clip_z0
    solver = DPMSolverPP(schedule, steps, order)
    z = z_T if z_T is not None else torch.randn(shape, generator=generator, device=device, dtype=dtype)
    z0_prev = None
    for i, t in enumerate(solver.timesteps):
        t_batch = torch.full((z.shape[0],), t, device=z.device, dtype=torch.long)
        eps = eps_fn(z, t_batch)
        z0 = (z - solver.sigma[i] * eps) / solver.alpha[i]
        if clip_z0:
            z0 = z0.clamp(-clip_z0, clip_z0)
        z, z0_prev = solver.step(i, z, z0, z0_prev), z0
    return z


def sample(schedule: NoiseSchedule, sampler: str, eps_fn: EpsFn, shape: tuple[int, ...], **kw) -> torch.Tensor:
    """Run the named sampler (``SAMPLERS``); ``eta`` applies to DDIM only."""
    if sampler == "ddim":
        return schedule.ddim_sample(eps_fn, shape, **kw)
    if sampler == "dpmpp":
        eta = kw.pop("eta", None)
        if eta:
            raise ValueError(f"DPM-Solver++ is deterministic: eta must be 0 or unset, got {eta}")
        return dpmpp_sample(schedule, eps_fn, shape, **kw)
    raise ValueError(f"sampler must be one of {', '.join(SAMPLERS)}, got {sampler!r}")


def epsilon_loss(eps_pred: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """L_lat: mean squared error between predicted and true noise."""
    if eps_pred.shape != noise.shape:
        raise ValueError(f"eps prediction {list(eps_pred.shape)} and noise {list(noise.shape)} differ in shape")
    return (eps_pred - noise).pow(2).mean()


def classifier_free_guidance(eps_cond: torch.Tensor, eps_uncond: torch.Tensor, scale: float) -> torch.Tensor:
    """eps_uncond + s (eps_cond - eps_uncond); s = 1 gives the conditional prediction."""
    return eps_uncond + scale * (eps_cond - eps_uncond)
