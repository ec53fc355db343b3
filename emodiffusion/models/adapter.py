"""F_apt, the Emotion Adapter: an emotion classifier of upper-face motion, and L_upper.

The classifier is a skip transformer encoder (4 layers, 4 heads in the paper) over
[class token, frames]; the class token's output gives the logits of the nine emotions.

``upper_denoiser_loss`` is the paper's eq. 6: L_upper = lambda_lat L_lat + lambda_apt L_apt with
L_apt the cross-entropy of the frozen adapter on the frozen upper VAE's decoding of the denoiser's
z_0 estimate. The VAE and the adapter take no gradient, but the gradient passes through them
into the denoiser (so the decode here is NOT under no_grad).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from emodiffusion.schedulers import NoiseSchedule
from emodiffusion.models.config import AdapterConfig
from emodiffusion.models.layers import SinusoidalPositionalEncoding, SkipTransformerEncoder
from emodiffusion.models.vae import MotionVAE


class EmotionAdapter(nn.Module):
    """Upper-face motion [B, T, channels] + valid-mask [B, T] -> logits [B, 9]."""

    def __init__(self, channels: int, cfg: AdapterConfig | None = None):
        super().__init__()
        cfg = cfg or AdapterConfig()
        cfg.validate()
        self.cfg = cfg
        self.channels = channels
        d = cfg.d_model
        self.input_proj = nn.Linear(channels, d)
        self.class_token = nn.Parameter(torch.randn(1, 1, d) * 0.02)
        self.pos = SinusoidalPositionalEncoding(d)
        self.encoder = SkipTransformerEncoder(d, cfg.transformer)
        self.head = nn.Linear(d, cfg.num_classes)

    def forward(self, motion: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        if motion.ndim != 3 or motion.shape[-1] != self.channels:
            raise ValueError(f"adapter input must be [batch, frames, {self.channels}], got {list(motion.shape)}")
        B = motion.shape[0]
        h = torch.cat([self.class_token.expand(B, -1, -1), self.input_proj(motion)], dim=1)
        full_mask = None if mask is None else torch.cat([mask.new_ones(B, 1), mask], dim=1)
        h = self.encoder(self.pos(h), full_mask)
        return self.head(h[:, 0])

    def loss(self, motion: torch.Tensor, mask: torch.Tensor | None, emotion: torch.Tensor) -> dict[str, torch.Tensor]:
        """Cross-entropy and accuracy over the labelled clips (emotion >= 0)."""
        return labelled_cross_entropy(self(motion, mask), emotion)


def labelled_cross_entropy(logits: torch.Tensor, emotion: torch.Tensor,
                           weights: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """{"loss", "accuracy", "count"} over clips with a label; unlabelled (-1) ones are left out.

    ``weights`` [B] (optional) weight each clip's cross-entropy: loss = sum(w ce) / sum(w) over
    the labelled clips. With no labelled clip the loss is an exact zero that still belongs to the
    graph.
    """
    labelled = emotion >= 0
    count = labelled.sum()
    if int(count) == 0:
        zero = logits.sum() * 0.0
        return {"loss": zero, "accuracy": zero.detach(), "count": count}
    sel_logits, sel_labels = logits[labelled], emotion[labelled]
    per_clip = F.cross_entropy(sel_logits, sel_labels, reduction="none")
    if weights is None:
        loss = per_clip.mean()
    else:
        w = weights[labelled].to(per_clip.dtype)
        loss = (w * per_clip).sum() / w.sum().clamp_min(1e-12)
    accuracy = (sel_logits.argmax(dim=-1) == sel_labels).float().mean()
    return {"loss": loss, "accuracy": accuracy, "count": count}


APT_WEIGHTINGS = ("uniform", "alpha_bar")


def upper_denoiser_loss(
    *,
    schedule: NoiseSchedule,
    eps_pred: torch.Tensor,
    noise: torch.Tensor,
    z_t: torch.Tensor,
    t: torch.Tensor,
    upper_vae: MotionVAE,
    adapter: EmotionAdapter,
    mask: torch.Tensor,
    emotion: torch.Tensor,
    lambda_lat: float = 1.0,
    lambda_apt: float = 10.0,
    upper_channels: list[int] | None = None,
    to_vae_latent=None,
    apt_weighting: str = "uniform",
    z0: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """L_upper = lambda_lat * L_lat + lambda_apt * L_apt (eq. 6).

    ``eps_pred`` is the denoiser's output for ``z_t`` at steps ``t`` (the noise, or z_0 when the
    schedule's ``prediction`` is "sample"; ``z0``, the true latent, is then required); ``mask`` [B, L] gives the
    frames to decode. ``upper_channels`` selects the upper face from the decoding when the VAE
    covers more (the single-VAE ablation). ``to_vae_latent`` maps the diffusion's (normalised)
    latent back to the VAE's scale before decoding (identity if None). ``upper_vae`` and
    ``adapter`` must be frozen (see ``layers.freeze``): this refuses them otherwise, since their
    weights would silently drift.

    ``apt_weighting``: "uniform" averages L_apt over the clips as eq. 5 is written; "alpha_bar"
    weights each clip by abar_t (so the noisiest steps, where the z_0 estimate divides by
    sqrt(abar_t) ~ 0.07, count little). Neither helps when the adapter cannot read the VAE's
    decodings; see docs/model.md for the measured runs.
    """
    if apt_weighting not in APT_WEIGHTINGS:
        raise ValueError(f"apt_weighting must be one of {', '.join(APT_WEIGHTINGS)}, got {apt_weighting!r}")
    for name, module in (("upper_vae", upper_vae), ("adapter", adapter)):
        if any(p.requires_grad for p in module.parameters()):
            raise ValueError(f"{name} must be frozen for L_apt (call emodiffusion.models.layers.freeze on it)")
    if z0 is None and schedule.cfg.prediction != "epsilon":
        raise ValueError("L_lat of a z_0-predicting denoiser needs the true z0")
    lat = schedule.lat_loss(eps_pred, noise, z0)
    out = {"lat": lat}
    if lambda_apt > 0:
        z0_hat = schedule.output_to_z0(z_t, t, eps_pred)
        if to_vae_latent is not None:
            z0_hat = to_vae_latent(z0_hat)
        motion = upper_vae.decode(z0_hat, mask)
        if upper_channels is not None:
            motion = motion[..., list(upper_channels)]
        weights = schedule.alphas_cumprod.to(eps_pred.device)[t].float() if apt_weighting == "alpha_bar" else None
        ce = labelled_cross_entropy(adapter(motion, mask), emotion, weights)
        out.update(apt=ce["loss"], apt_accuracy=ce["accuracy"], apt_count=ce["count"])
        out["total"] = lambda_lat * lat + lambda_apt * ce["loss"]
    else:
        out["total"] = lambda_lat * lat
    return out
