"""Pieces every trained baseline shares: the config base, the audio front end, masked losses,
the masked conv block, and a cosine-schedule diffusion in raw blendshape space.

All baselines read audio through the SAME front end as EmoDiffusion (``build_audio_encoder`` with
an ``AudioEncoderConfig``), so a difference in the results comes from the motion model, not from
the audio features. Masks follow the dataset's convention: True = valid frame.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from emodiffusion.blendshapes import MODEL_51
from emodiffusion.models.config import ConfigError, from_dict

NUM_CHANNELS = len(MODEL_51)


class BaselineConfigMixin:
    """JSON round trip that refuses unknown keys (models.config's ``from_dict``), plus checks."""

    def to_json(self) -> dict:
        return dataclasses.asdict(self)  # type: ignore[arg-type]

    @classmethod
    def from_json(cls, data: dict, where: str | None = None):
        cfg = from_dict(cls, data, where or cls.__name__)
        cfg.validate(where or cls.__name__)
        return cfg


def check(cond: bool, where: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{where}: {msg}")


def check_positive_int(value, where: str) -> None:
    check(isinstance(value, int) and not isinstance(value, bool) and value >= 1, where,
          f"must be an int >= 1, got {value!r}")


# -- audio --------------------------------------------------------------------------------------
def audio_condition(encoder: nn.Module, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """The per-frame audio embeddings [B, L, d] of a training batch, and the batch's frame mask.

    Uses the dataset's cached frozen features when present (wav2vec2), as EmoDiffusion's
    denoiser stage does; otherwise encodes the raw audio, whose valid samples are
    ``lengths * samples_per_frame``.
    """
    mask = batch["mask"]
    if "features" in batch:
        return encoder.project(batch["features"], mask), mask
    spf = round(encoder.sample_rate / encoder.fps)
    feats, audio_mask = encoder.encode_frozen(batch["audio"], batch["lengths"] * spf, num_frames=mask.shape[1])
    if not torch.equal(audio_mask, mask):
        raise ValueError(f"audio gives {audio_mask.sum(1).tolist()} frames per clip but the blendshapes have "
                         f"{mask.sum(1).tolist()}; the batch's audio and motion do not line up")
    return encoder.project(feats, mask), mask


def check_motion(x: torch.Tensor, where: str) -> None:
    if x.ndim != 3 or x.shape[-1] != NUM_CHANNELS:
        raise ValueError(f"{where}: expected [batch, frames, {NUM_CHANNELS}] blendshapes, got {list(x.shape)}")


# -- losses -------------------------------------------------------------------------------------
def masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over valid frames and all channels (padded frames count for nothing)."""
    m = mask.unsqueeze(-1).to(pred.dtype)
    return ((pred - target) ** 2 * m).sum() / (m.sum() * pred.shape[-1]).clamp_min(1.0)


def masked_velocity_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """MSE of frame-to-frame differences, over pairs of frames that are both valid."""
    pair = mask[:, 1:] & mask[:, :-1]
    return masked_mse(pred[:, 1:] - pred[:, :-1], target[:, 1:] - target[:, :-1], pair)


def motion_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, velocity_weight: float,
                key: str) -> dict:
    """{key: masked MSE, "velocity" when weighted, "total" = "loss" = their weighted sum}."""
    out = {key: masked_mse(pred, target, mask)}
    total = out[key]
    if velocity_weight > 0:
        out["velocity"] = masked_velocity_mse(pred, target, mask)
        total = total + velocity_weight * out["velocity"]
    out["total"] = out["loss"] = total
    return out


def zero_padding(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return x * mask.unsqueeze(-1).to(x.dtype)


class MaskedConvBlock(nn.Module):
    """A residual centred 1-D conv over time, re-masked so zero padding equals a lone clip's edge."""

    def __init__(self, dim: int, kernel: int):
        super().__init__()
        if kernel % 2 != 1:
            raise ValueError(f"conv kernel must be odd (centred), got {kernel}")
        self.conv = nn.Conv1d(dim, dim, kernel, padding=kernel // 2)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        x = zero_padding(x, mask)
        return zero_padding(x + F.gelu(self.conv(x.transpose(1, 2)).transpose(1, 2)), mask)


def plain_transformer(d_model: int, layers: int, heads: int, ff_dim: int, dropout: float,
                      activation: str) -> nn.TransformerEncoder:
    """A pre-norm transformer encoder stack (no nested-tensor fast path: same maths padded or not)."""
    layer = nn.TransformerEncoderLayer(d_model, heads, ff_dim, dropout, activation, batch_first=True, norm_first=True)
    return nn.TransformerEncoder(layer, layers, norm=nn.LayerNorm(d_model), enable_nested_tensor=False)


# -- raw-space diffusion (MDM, FaceDiffuser) ----------------------------------------------------
def to_diffusion_space(blendshapes: torch.Tensor) -> torch.Tensor:
    """ARKit weights in [0, 1] -> [-1, 1], the range the unit-variance noise is scaled for."""
    return blendshapes * 2.0 - 1.0


def from_diffusion_space(x: torch.Tensor) -> torch.Tensor:
    return (x + 1.0) * 0.5


@dataclass
class RawDiffusionConfig(BaselineConfigMixin):
    """Cosine schedule (Nichol & Dhariwal 2021) as MDM and FaceDiffuser use; x0 is predicted."""

    train_steps: int = 1000
    cosine_s: float = 0.008
    sample_steps: int = 50
    sampler: str = "ddim"     # "ddim" (eta = 0 deterministic given the noise) or "ddpm" (ancestral)
    eta: float = 0.0          # DDIM only

    def validate(self, where: str = "diffusion") -> None:
        check(isinstance(self.train_steps, int) and self.train_steps >= 2, f"{where}.train_steps", "must be an int >= 2")
        check(isinstance(self.sample_steps, int) and 1 <= self.sample_steps <= self.train_steps,
              f"{where}.sample_steps", f"must be an int in [1, train_steps={self.train_steps}], got {self.sample_steps!r}")
        check(self.cosine_s > 0, f"{where}.cosine_s", "must be > 0")
        check(self.sampler in ("ddim", "ddpm"), f"{where}.sampler", f"must be 'ddim' or 'ddpm', got {self.sampler!r}")
        check(self.eta >= 0, f"{where}.eta", "must be >= 0")


def cosine_alphas_cumprod(steps: int, s: float = 0.008, max_beta: float = 0.999) -> torch.Tensor:
    """abar_t = f(t + 1) / f(0), f(u) = cos(((u / T) + s) / (1 + s) * pi / 2)^2, betas capped at max_beta."""
    u = torch.arange(steps + 1, dtype=torch.float64)
    f = torch.cos(((u / steps) + s) / (1 + s) * math.pi / 2) ** 2
    betas = (1 - f[1:] / f[:-1]).clamp(max=max_beta)
    return torch.cumprod(1 - betas, dim=0)


class RawDiffusion:
    """Noising, the x0 training target, and DDIM / DDPM sampling for x0-predicting denoisers.

    Steps are 0-based: t = 0 is the least noisy. Sampling visits ``steps`` evenly spaced steps
    (respacing); DDPM then uses the respaced posterior q(x_prev | x_t, x0), as MDM does.
    """

    def __init__(self, cfg: RawDiffusionConfig):
        cfg.validate()
        self.cfg = cfg
        self.alphas_cumprod = cosine_alphas_cumprod(cfg.train_steps, cfg.cosine_s)

    def _abar(self, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        return self.alphas_cumprod.to(like.device)[t.long()].to(like.dtype).view(-1, *([1] * (like.ndim - 1)))

    def training_draw(self, x0: torch.Tensor, generator: torch.Generator | None) -> tuple[torch.Tensor, torch.Tensor]:
        """(t [B], x_t) with t uniform over all steps and fresh Gaussian noise."""
        t = torch.randint(0, self.cfg.train_steps, (x0.shape[0],), generator=generator, device=x0.device)
        noise = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
        ab = self._abar(t, x0)
        return t, ab.sqrt() * x0 + (1 - ab).sqrt() * noise

    def timesteps(self, steps: int | None) -> list[int]:
        """Descending steps from the noisiest, evenly spaced."""
        steps = self.cfg.sample_steps if steps is None else steps
        T = self.cfg.train_steps
        if not isinstance(steps, int) or not 1 <= steps <= T:
            raise ValueError(f"sampling steps must be an int in [1, {T}], got {steps!r}")
        return sorted({int(round(x)) for x in torch.linspace(0, T - 1, steps).tolist()}, reverse=True)

    @torch.no_grad()
    def sample(self, x0_fn, shape: tuple[int, ...], *, steps: int | None = None, generator=None,
               device=None, dtype=torch.float32) -> torch.Tensor:
        """Run the reverse process from N(0, I); ``x0_fn(x_t, t [B]) -> x0 estimate``."""
        x = torch.randn(shape, generator=generator, device=device, dtype=dtype)
        ts = self.timesteps(steps)
        abar = self.alphas_cumprod
        for i, t in enumerate(ts):
            x0 = x0_fn(x, torch.full((shape[0],), t, device=x.device, dtype=torch.long))
            a_t = float(abar[t])
            a_prev = float(abar[ts[i + 1]]) if i + 1 < len(ts) else 1.0
            if i + 1 == len(ts):
                x = x0
                break
            if self.cfg.sampler == "ddpm":
                beta = 1 - a_t / a_prev  # the respaced step's beta
                c0 = a_prev ** 0.5 * beta / (1 - a_t)
                ct = (1 - beta) ** 0.5 * (1 - a_prev) / (1 - a_t)
                sigma = (beta * (1 - a_prev) / (1 - a_t)) ** 0.5
                x = c0 * x0 + ct * x
            else:
                eps = (x - a_t ** 0.5 * x0) / (1 - a_t) ** 0.5
                sigma = self.cfg.eta * ((1 - a_prev) / (1 - a_t) * (1 - a_t / a_prev)) ** 0.5
                x = a_prev ** 0.5 * x0 + max(1 - a_prev - sigma ** 2, 0.0) ** 0.5 * eps
            if sigma > 0:
                x = x + sigma * torch.randn(x.shape, generator=generator, device=x.device, dtype=x.dtype)
        return x
