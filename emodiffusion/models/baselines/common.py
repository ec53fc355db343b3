"""Pieces every trained baseline shares: the config base, the audio front end, masked losses,
the masked conv block, and a cosine-schedule diffusion in raw blendshape space (the motion
losses are in ``models.losses``).

All baselines read audio through the SAME front end as EmoDiffusion (``build_audio_encoder`` with
an ``AudioEncoderConfig``), so a difference in the results comes from the motion model, not from
the audio features. Masks follow the dataset's convention: True = valid frame.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from emodiffusion.blendshapes import MODEL_51
from emodiffusion.jsonconfig import ConfigError, from_dict
from emodiffusion.schedulers import DDIMScheduler, cosine_alphas_cumprod
from emodiffusion.timing import samples_per_frame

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
    spf = round(samples_per_frame(encoder.sample_rate, encoder.fps))
    feats, audio_mask = encoder.encode_frozen(batch["audio"], batch["lengths"] * spf, num_frames=mask.shape[1],
                                              phones=batch.get("phones"))  # the dataset's cached track, if any
    if not torch.equal(audio_mask, mask):
        raise ValueError(f"audio gives {audio_mask.sum(1).tolist()} frames per clip but the blendshapes have "
                         f"{mask.sum(1).tolist()}; the batch's audio and motion do not line up")
    return encoder.project(feats, mask), mask


def check_motion(x: torch.Tensor, where: str) -> None:
    if x.ndim != 3 or x.shape[-1] != NUM_CHANNELS:
        raise ValueError(f"{where}: expected [batch, frames, {NUM_CHANNELS}] blendshapes, got {list(x.shape)}")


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


class RawDiffusion:
    """Noising and the x0 training target for x0-predicting denoisers; sampling with the project's
    ``DDIMScheduler`` ("linspace" spacing: ``steps`` evenly spaced steps; DDPM then uses the
    respaced posterior q(x_prev | x_t, x0), as MDM does). Steps are 0-based: t = 0 is the least noisy.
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

    def scheduler(self) -> DDIMScheduler:
        """The project's one sampler, with these models' spacing and x0 prediction."""
        return DDIMScheduler(self.alphas_cumprod, timestep_spacing="linspace", prediction_type="sample",
                             sampler=self.cfg.sampler, eta=self.cfg.eta)

    def timesteps(self, steps: int | None) -> list[int]:
        """Descending steps from the noisiest, evenly spaced."""
        return self.scheduler().timesteps(self.cfg.sample_steps if steps is None else steps)

    def sample(self, x0_fn, shape: tuple[int, ...], *, steps: int | None = None, generator=None,
               device=None, dtype=torch.float32) -> torch.Tensor:
        """Run the reverse process from N(0, I); ``x0_fn(x_t, t [B]) -> x0 estimate``."""
        return self.scheduler().sample(x0_fn, shape, steps=self.cfg.sample_steps if steps is None else steps,
                                       generator=generator, device=device, dtype=dtype)
