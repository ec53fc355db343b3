"""Every training loss of the project, as plain functions of tensors.

Masks follow the dataset's convention: True = valid frame; padded frames count for nothing.

    EmoDiffusion  VAE: reconstruction + KL; adapter: labelled cross-entropy; denoiser: L_lat
                  (``latent_loss``), L_upper (eq. 6, ``upper_denoiser_loss``), the decoded-motion
                  and audio-motion terms
    baselines     masked MSE of the motion and of its velocity (``motion_loss``)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


# -- masked means ---------------------------------------------------------------------------------
def masked_mean(values: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of values [B, L, C] over valid frames (mask [B, L], True = valid) and channels."""
    if mask is None:
        return values.mean()
    m = mask.unsqueeze(-1).to(values.dtype)
    return (values * m).sum() / (m.sum() * values.shape[-1]).clamp_min(1.0)


def kl_to_standard_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, sigma^2) || N(0, 1)), summed over the latent and averaged over the batch."""
    kl = 0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar)
    return kl.flatten(1).sum(dim=1).mean()


def masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over valid frames and all channels."""
    return masked_mean((pred - target) ** 2, mask)


def masked_velocity_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """MSE of frame-to-frame differences, over pairs of frames that are both valid."""
    pair = mask[:, 1:] & mask[:, :-1]
    return masked_mse(pred[:, 1:] - pred[:, :-1], target[:, 1:] - target[:, :-1], pair)


def motion_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, velocity_weight: float,
                key: str) -> dict:
    """The baselines' loss: {key: masked MSE, "velocity" when weighted, "total" = "loss" = their weighted sum}."""
    out = {key: masked_mse(pred, target, mask)}
    total = out[key]
    if velocity_weight > 0:
        out["velocity"] = masked_velocity_mse(pred, target, mask)
        total = total + velocity_weight * out["velocity"]
    out["total"] = out["loss"] = total
    return out


# -- the VAE --------------------------------------------------------------------------------------
def reconstruction_loss(recon: torch.Tensor, x: torch.Tensor, mask: torch.Tensor | None, kind: str) -> torch.Tensor:
    """"mse" or "smooth_l1" of ``recon`` against ``x`` [B, L, C] over valid frames."""
    if kind == "mse":
        per = (recon - x).pow(2)
    else:
        per = F.smooth_l1_loss(recon, x, reduction="none")
    return masked_mean(per, mask)


def kl_to_standard_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, sigma^2) || N(0, 1)), summed over the latent and averaged over the batch."""
    kl = 0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar)
    return kl.flatten(1).sum(dim=1).mean()


# -- the denoiser ---------------------------------------------------------------------------------
def epsilon_loss(eps_pred: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """Mean squared error between a prediction and its target (the noise, or z_0)."""
    if eps_pred.shape != noise.shape:
        raise ValueError(f"eps prediction {list(eps_pred.shape)} and noise {list(noise.shape)} differ in shape")
    return (eps_pred - noise).pow(2).mean()


def latent_loss(schedule, out: torch.Tensor, noise: torch.Tensor, z0: torch.Tensor | None) -> torch.Tensor:
    """L_lat: the MSE of the denoiser's output against what it predicts (noise, or z_0 for "sample")."""
    return epsilon_loss(out, schedule.target(noise, z0))


def audio_motion_loss(guess: dict, target: dict, mask: torch.Tensor) -> torch.Tensor:
    """Mean over the parts of the masked MSE of a per-frame motion guess (standardised units)."""
    return torch.stack([masked_mean((guess[p] - target[p]).pow(2), mask) for p in target]).mean()


# -- the Emotion Adapter and L_upper ------------------------------------------------------------------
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
    schedule,
    eps_pred: torch.Tensor,
    noise: torch.Tensor,
    z_t: torch.Tensor,
    t: torch.Tensor,
    upper_vae: nn.Module,
    adapter: nn.Module,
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
    lat = latent_loss(schedule, eps_pred, noise, z0)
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
