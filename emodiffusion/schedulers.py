"""Noise schedules and the DDIM / DDPM and DPM-Solver++ samplers: pure tensor maths, no network.

Closed forms used throughout (abar_t = prod_{s<=t} (1 - beta_s)):
    q(x_t | x_0) = N(sqrt(abar_t) x_0, (1 - abar_t) I)
    x_0 estimate  = (x_t - sqrt(1 - abar_t) eps) / sqrt(abar_t)
    DDIM step     x_prev = sqrt(abar_prev) x_0 + sqrt(1 - abar_prev - sigma^2) eps + sigma noise,
                  sigma = eta sqrt((1 - abar_prev) / (1 - abar_t) (1 - abar_t / abar_prev))
Steps are 0-based: t = 0 is the least noisy, t = train_steps - 1 the most.

``NoiseSchedule`` is the training side of EmoDiffusion's latent diffusion (q_sample, targets,
conversions between noise and x_0). ``DDIMScheduler`` is the sampler every model can use: EmoDiffusion
and the raw-space baselines (MDM, FaceDiffuser) all step with it, each with its own timestep
spacing (``TIMESTEP_SPACINGS``), as diffusers' ``timestep_spacing`` option does. ``DPMSolverPP``
(DPM-Solver++(2M)) visits the same timesteps and reaches DDIM 50's quality in a few steps; the
shipped pipeline samples with it (``SAMPLERS`` names the two for the pipeline's ``sampler``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch

from emodiffusion.jsonconfig import JsonMixin, check

ModelFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (x_t [B, ...], t [B]) -> eps or x_0

#: How a sampler picks ``steps`` of the ``train_steps`` (descending).
#: strided   every (T // steps)-th step, ending at T - 1 (EmoDiffusion)
#: linspace  round(linspace(0, T - 1, steps)) (MDM, FaceDiffuser; diffusers' "linspace")
#: leading / trailing   as diffusers' options of the same names
TIMESTEP_SPACINGS = ("strided", "linspace", "leading", "trailing")


@dataclass
class DiffusionConfig(JsonMixin):
    """DDPM training schedule and DDIM sampling (the paper: 1000 steps, betas 8.5e-4 .. 0.012, 50 at test)."""

    train_steps: int = 1000
    beta_start: float = 8.5e-4
    beta_end: float = 0.012
    schedule: str = "scaled_linear"   # "linear" (the paper's text) or "scaled_linear" (MLD / diffusers)
    sample_steps: int = 50
    eta: float = 0.0
    guidance_scale: float = 1.0       # classifier-free guidance on the emotion condition (1 = off)
    clip_z0: float = 0.0              # DDIM: clamp z_0 estimates to [-c, c] (normalised latents); 0 = off
    # What the denoiser outputs: "epsilon" (the paper, MLD) or "sample" (z_0 itself, MDM's choice).
    # L_lat is the MSE of that output against its target. See docs/model.md for why it matters.
    prediction: str = "epsilon"

    def validate(self, where: str = "diffusion") -> None:
        check(self.prediction in ("epsilon", "sample"), f"{where}.prediction",
              f"must be 'epsilon' or 'sample', got {self.prediction!r}")
        check(self.schedule in ("linear", "scaled_linear"), f"{where}.schedule", f"must be 'linear' or 'scaled_linear', got {self.schedule!r}")
        check(isinstance(self.train_steps, int) and self.train_steps >= 2, f"{where}.train_steps", "must be an int >= 2")
        check(0 < self.beta_start < self.beta_end < 1, where, "need 0 < beta_start < beta_end < 1")
        check(isinstance(self.sample_steps, int) and 1 <= self.sample_steps <= self.train_steps, f"{where}.sample_steps",
              f"must be an int in [1, train_steps={self.train_steps}]")
        check(self.eta >= 0, f"{where}.eta", "must be >= 0")
        check(self.clip_z0 >= 0, f"{where}.clip_z0", "must be >= 0 (0 = off)")


def make_betas(cfg: DiffusionConfig) -> torch.Tensor:
    """``linear``: beta linear in t; ``scaled_linear``: sqrt(beta) linear in t (diffusers, MLD)."""
    if cfg.schedule == "linear":
        return torch.linspace(cfg.beta_start, cfg.beta_end, cfg.train_steps, dtype=torch.float64)
    return torch.linspace(cfg.beta_start ** 0.5, cfg.beta_end ** 0.5, cfg.train_steps, dtype=torch.float64) ** 2


def cosine_alphas_cumprod(steps: int, s: float = 0.008, max_beta: float = 0.999) -> torch.Tensor:
    """abar_t = f(t + 1) / f(0), f(u) = cos(((u / T) + s) / (1 + s) * pi / 2)^2, betas capped at max_beta
    (Nichol & Dhariwal 2021; MDM and FaceDiffuser)."""
    u = torch.arange(steps + 1, dtype=torch.float64)
    f = torch.cos(((u / steps) + s) / (1 + s) * math.pi / 2) ** 2
    betas = (1 - f[1:] / f[:-1]).clamp(max=max_beta)
    return torch.cumprod(1 - betas, dim=0)


def timestep_schedule(train_steps: int, steps, spacing: str) -> list[int]:
    """The descending steps a sampler visits (see ``TIMESTEP_SPACINGS``)."""
    T = train_steps
    if not isinstance(steps, int) or isinstance(steps, bool) or not 1 <= steps <= T:
        raise ValueError(f"sampling steps must be an int in [1, {T}], got {steps!r}")
    if spacing == "strided":
        ratio = T // steps
        offset = T - 1 - (steps - 1) * ratio  # start at the noisiest step
        return [offset + i * ratio for i in range(steps)][::-1]
    if spacing == "linspace":
        return sorted({int(round(x)) for x in torch.linspace(0, T - 1, steps).tolist()}, reverse=True)
    if spacing == "leading":
        return [i * (T // steps) for i in range(steps)][::-1]
    if spacing == "trailing":
        return [int(round(T - i * T / steps)) - 1 for i in range(steps)]
    raise ValueError(f"timestep spacing must be one of {', '.join(TIMESTEP_SPACINGS)}, got {spacing!r}")


class DDIMScheduler:
    """One reverse step at a time over a table of abar_t (float64 on the CPU).

    ``prediction_type``: what the model outputs, "epsilon" (the noise) or "sample" (x_0).
    ``sampler``: "ddim" (eta = 0 deterministic given the starting noise, eta = 1 DDPM's variance)
    or "ddpm" (the respaced ancestral posterior q(x_prev | x_t, x_0), as MDM samples).
    ``clip_sample`` (0 = off) clamps each x_0 estimate to [-c, c] and re-derives the noise from it.
    The last step returns the x_0 estimate (abar_prev = 1). All randomness comes from ``generator``.
    """

    def __init__(self, alphas_cumprod: torch.Tensor, *, timestep_spacing: str = "strided",
                 prediction_type: str = "epsilon", sampler: str = "ddim", eta: float = 0.0, clip_sample: float = 0.0):
        if timestep_spacing not in TIMESTEP_SPACINGS:
            raise ValueError(f"timestep_spacing must be one of {', '.join(TIMESTEP_SPACINGS)}, got {timestep_spacing!r}")
        if prediction_type not in ("epsilon", "sample"):
            raise ValueError(f"prediction_type must be 'epsilon' or 'sample', got {prediction_type!r}")
        if sampler not in ("ddim", "ddpm"):
            raise ValueError(f"sampler must be 'ddim' or 'ddpm', got {sampler!r}")
        if eta < 0:
            raise ValueError(f"eta must be >= 0, got {eta}")
        self.alphas_cumprod = alphas_cumprod
        self.timestep_spacing, self.prediction_type = timestep_spacing, prediction_type
        self.sampler, self.eta, self.clip_sample = sampler, eta, clip_sample

    @property
    def num_train_steps(self) -> int:
        return len(self.alphas_cumprod)

    def timesteps(self, steps: int) -> list[int]:
        return timestep_schedule(self.num_train_steps, steps, self.timestep_spacing)

    def step(self, output: torch.Tensor, t: int, prev_t: int | None, x: torch.Tensor,
             generator: torch.Generator | None = None) -> torch.Tensor:
        """x_t -> x_prev given the model's ``output`` at step ``t``; ``prev_t`` None = the last step."""
        a_t = float(self.alphas_cumprod[t])
        if self.prediction_type == "epsilon":
            eps = output
            x0 = (x - (1 - a_t) ** 0.5 * eps) / a_t ** 0.5
        else:
            x0, eps = output, None
        if self.clip_sample:  # keep the x_0 estimate in the range the data occupies
            x0, eps = x0.clamp(-self.clip_sample, self.clip_sample), None
        if prev_t is None:
            return x0
        a_prev = float(self.alphas_cumprod[prev_t])
        if self.sampler == "ddpm":
            beta = 1 - a_t / a_prev  # the respaced step's beta
            c0 = a_prev ** 0.5 * beta / (1 - a_t)
            ct = (1 - beta) ** 0.5 * (1 - a_prev) / (1 - a_t)
            sigma = (beta * (1 - a_prev) / (1 - a_t)) ** 0.5
            x = c0 * x0 + ct * x
        else:
            if eps is None:
                eps = (x - a_t ** 0.5 * x0) / (1 - a_t) ** 0.5
            sigma = self.eta * ((1 - a_prev) / (1 - a_t) * (1 - a_t / a_prev)) ** 0.5
            direction = max(1 - a_prev - sigma ** 2, 0.0) ** 0.5 * eps
            x = a_prev ** 0.5 * x0 + direction
        if sigma > 0:
            x = x + sigma * torch.randn(x.shape, generator=generator, device=x.device, dtype=x.dtype)
        return x

    @torch.no_grad()
    def sample(self, model_fn: ModelFn, shape: tuple[int, ...], *, steps: int, generator=None, device=None,
               dtype=torch.float32, x_T: torch.Tensor | None = None) -> torch.Tensor:
        """The whole reverse process from N(0, I) (or ``x_T``) to x_0."""
        x = x_T if x_T is not None else torch.randn(shape, generator=generator, device=device, dtype=dtype)
        ts = self.timesteps(steps)
        for i, t in enumerate(ts):
            output = model_fn(x, torch.full((x.shape[0],), t, device=x.device, dtype=torch.long))
            x = self.step(output, t, ts[i + 1] if i + 1 < len(ts) else None, x, generator)
        return x


class DPMSolverPP:
    """DPM-Solver++ (Lu et al. 2022), multistep, in data (x_0) prediction; order 1 or 2 ("2M").

    Pure, as ``DDIMScheduler``: ``step`` maps x_t to x_prev given the model's output at t and, for
    order 2, the step before (``previous`` = (its t, its x_0 estimate)); no state is kept. With
    alpha = sqrt(abar), sigma = sqrt(1 - abar), lambda = log(alpha / sigma), h = lambda_prev - lambda_t:
        x_prev = (sigma_prev / sigma_t) x - alpha_prev (exp(-h) - 1) D
    with D = x0_t (order 1: DDIM with eta = 0) or (1 + 1/(2r)) x0_t - 1/(2r) x0_before,
    r = h_before / h (order 2). The first step is first order (no history) and the last returns
    the x_0 estimate (abar_prev = 1, h infinite), as diffusers' ``final_sigmas_type="zero"``.
    """

    def __init__(self, alphas_cumprod: torch.Tensor, *, timestep_spacing: str = "strided",
                 prediction_type: str = "epsilon", order: int = 2, clip_sample: float = 0.0):
        if order not in (1, 2):
            raise ValueError(f"DPM-Solver++ order must be 1 or 2, got {order}")
        self.ddim = DDIMScheduler(alphas_cumprod, timestep_spacing=timestep_spacing,
                                  prediction_type=prediction_type, clip_sample=clip_sample)
        self.alphas_cumprod, self.order = alphas_cumprod, order

    def timesteps(self, steps: int) -> list[int]:
        return self.ddim.timesteps(steps)

    def predicted_x0(self, output: torch.Tensor, t: int, x: torch.Tensor) -> torch.Tensor:
        """The x_0 estimate at step t (clamped as DDIM clamps it)."""
        return self.ddim.step(output, t, None, x)

    def _lambda(self, t: int | None) -> float:
        a = 1.0 if t is None else float(self.alphas_cumprod[t])
        return math.log(a ** 0.5 / (1 - a) ** 0.5) if a < 1 else math.inf

    def step(self, output: torch.Tensor, t: int, prev_t: int | None, x: torch.Tensor,
             previous: tuple[int, torch.Tensor] | None = None) -> torch.Tensor:
        """x_t -> x_prev; ``prev_t`` None = the last step; ``previous`` (t, x_0 estimate) of the step before."""
        x0 = self.predicted_x0(output, t, x)
        if prev_t is None:  # the last step lands on the estimate itself
            return x0
        a_t, a_prev = float(self.alphas_cumprod[t]), float(self.alphas_cumprod[prev_t])
        h = self._lambda(prev_t) - self._lambda(t)
        d = x0
        if self.order == 2 and previous is not None:
            r = (self._lambda(t) - self._lambda(previous[0])) / h
            d = (1 + 1 / (2 * r)) * x0 - (1 / (2 * r)) * previous[1]
        return ((1 - a_prev) / (1 - a_t)) ** 0.5 * x - a_prev ** 0.5 * math.expm1(-h) * d

    @torch.no_grad()
    def sample(self, model_fn: ModelFn, shape: tuple[int, ...], *, steps: int, generator=None, device=None,
               dtype=torch.float32, x_T: torch.Tensor | None = None) -> torch.Tensor:
        """The whole reverse process from N(0, I) (or ``x_T``) to x_0 (``generator``: the start only)."""
        x = x_T if x_T is not None else torch.randn(shape, generator=generator, device=device, dtype=dtype)
        ts = self.timesteps(steps)
        previous = None
        for i, t in enumerate(ts):
            output = model_fn(x, torch.full((x.shape[0],), t, device=x.device, dtype=torch.long))
            x, previous = (self.step(output, t, ts[i + 1] if i + 1 < len(ts) else None, x, previous),
                           (t, self.predicted_x0(output, t, x)))
        return x


#: The samplers of ``NoiseSchedule.sample``: DDIM (eta from the config) and DPM-Solver++(2M).
SAMPLERS = ("ddim", "dpmpp")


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

    def target(self, noise: torch.Tensor, z0: torch.Tensor | None) -> torch.Tensor:
        """What the denoiser's output is trained towards: the noise, or z_0 for "sample"."""
        if self.cfg.prediction == "sample":
            if z0 is None:
                raise ValueError("the target of a z_0-predicting denoiser is the true z0; pass it")
            return z0
        return noise

    def training_targets(self, z0: torch.Tensor, *, generator: torch.Generator | None = None):
        """(t, noise, z_t) for one training step: t uniform over all steps, noise ~ N(0, I)."""
        t = self.sample_timesteps(z0.shape[0], generator=generator, device=z0.device)
        noise = torch.randn(z0.shape, generator=generator, device=z0.device, dtype=z0.dtype)
        return t, noise, self.q_sample(z0, t, noise)

    def ddim_timesteps(self, steps: int | None = None) -> list[int]:
        """The descending steps a DDIM run visits ("strided": every T // steps-th, ending at T - 1)."""
        return timestep_schedule(self.num_steps, steps or self.cfg.sample_steps, "strided")

    def scheduler(self, *, eta: float | None = None, clip_z0: float | None = None) -> DDIMScheduler:
        """The DDIM sampler over this schedule, for a noise-predicting ``eps_fn``."""
        return DDIMScheduler(self.alphas_cumprod, timestep_spacing="strided", prediction_type="epsilon",
                             eta=self.cfg.eta if eta is None else eta,
                             clip_sample=self.cfg.clip_z0 if clip_z0 is None else clip_z0)

    @torch.no_grad()
    def ddim_sample(self, eps_fn: ModelFn, shape: tuple[int, ...], *, steps: int | None = None,
                    eta: float | None = None, generator: torch.Generator | None = None,
                    device=None, dtype=torch.float32, z_T: torch.Tensor | None = None,
                    clip_z0: float | None = None) -> torch.Tensor:
        """Run DDIM from pure noise (or ``z_T``) to z_0; ``eps_fn(z_t, t)`` predicts the noise."""
        return self.scheduler(eta=eta, clip_z0=clip_z0).sample(
            eps_fn, shape, steps=steps or self.cfg.sample_steps, generator=generator, device=device, dtype=dtype,
            x_T=z_T)

    @torch.no_grad()
    def dpmpp_sample(self, eps_fn: ModelFn, shape: tuple[int, ...], *, steps: int | None = None, order: int = 2,
                     generator: torch.Generator | None = None, device=None, dtype=torch.float32,
                     z_T: torch.Tensor | None = None, clip_z0: float | None = None) -> torch.Tensor:
        """DPM-Solver++ from pure noise (or ``z_T``) to z_0, over DDIM's timesteps; as ``ddim_sample``."""
        solver = DPMSolverPP(self.alphas_cumprod, timestep_spacing="strided", prediction_type="epsilon", order=order,
                             clip_sample=self.cfg.clip_z0 if clip_z0 is None else clip_z0)
        return solver.sample(eps_fn, shape, steps=steps or self.cfg.sample_steps, generator=generator,
                             device=device, dtype=dtype, x_T=z_T)

    def sample(self, sampler: str, eps_fn: ModelFn, shape: tuple[int, ...], **kw) -> torch.Tensor:
        """Run the named sampler (``SAMPLERS``); ``eta`` applies to DDIM only."""
        if sampler == "ddim":
            return self.ddim_sample(eps_fn, shape, **kw)
        if sampler == "dpmpp":
            eta = kw.pop("eta", None)
            if eta:
                raise ValueError(f"DPM-Solver++ is deterministic: eta must be 0 or unset, got {eta}")
            return self.dpmpp_sample(eps_fn, shape, **kw)
        raise ValueError(f"sampler must be one of {', '.join(SAMPLERS)}, got {sampler!r}")


def classifier_free_guidance(eps_cond: torch.Tensor, eps_uncond: torch.Tensor, scale: float) -> torch.Tensor:
    """eps_uncond + s (eps_cond - eps_uncond); s = 1 gives the conditional prediction."""
    return eps_uncond + scale * (eps_cond - eps_uncond)
