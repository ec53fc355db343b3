"""The whole EmoDiffusion model: audio encoder, dual VAE, one denoiser per part, emotion adapter.

``generate`` runs the paper's inference: audio -> tau_theta -> DDIM in each part's latent space
-> the VAE decoders -> the parts merged into 51 channels.
"""

from __future__ import annotations

import torch
from torch import nn

from emodiffusion.audio.encoders import build_audio_encoder
from emodiffusion.diffusion import NoiseSchedule, sample
from emodiffusion.models.adapter import EmotionAdapter
from emodiffusion.models.config import ModelConfig
from emodiffusion.models.denoiser import LatentDenoiser
from emodiffusion.models.vae import DualVAE


class LatentNormalizer(nn.Module):
    """Maps a VAE latent to the diffusion's scale: (z - mean) / std, with a per-position mean and
    one scalar std, both measured on the training set before the denoiser stage (as Stable
    Diffusion scales its latents: the noise schedule assumes roughly unit variance)."""

    def __init__(self, tokens: int, dim: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(tokens, dim))
        self.register_buffer("std", torch.ones(()))

    def normalize(self, z: torch.Tensor) -> torch.Tensor:
        return (z - self.mean) / self.std

    def denormalize(self, z: torch.Tensor) -> torch.Tensor:
        return z * self.std + self.mean

    @torch.no_grad()
    def fit(self, latents: torch.Tensor) -> None:
        """latents [N, tokens, dim] of the training clips."""
        if latents.shape[0] < 2:
            raise ValueError("fitting the latent normaliser needs at least 2 clips")
        self.mean.copy_(latents.mean(dim=0))
        self.std.copy_((latents - self.mean).std().clamp_min(1e-6))


class EmoDiffusion(nn.Module):
    def __init__(self, cfg: ModelConfig | None = None):
        super().__init__()
        cfg = (cfg or ModelConfig()).validate()
        self.cfg = cfg
        self.audio_encoder = build_audio_encoder(cfg.audio)
        self.vae = DualVAE(cfg.vae)
        v = cfg.vae.vae
        self.denoisers = nn.ModuleDict({
            part: LatentDenoiser(v.latent_tokens, v.latent_dim, cfg.audio.out_dim, cfg.denoiser)
            for part in self.vae.part_names
        })
        # The adapter reads upper-face motion; in the single-VAE ablation it reads those channels
        # of the full decoding.
        self.adapter = EmotionAdapter(len(self.vae.regions.upper), cfg.adapter)
        self.latent_norm = nn.ModuleDict({part: LatentNormalizer(v.latent_tokens, v.latent_dim)
                                          for part in self.vae.part_names})
        self.schedule = NoiseSchedule(cfg.diffusion)

    @torch.no_grad()
    def generate(self, audio: torch.Tensor, lengths: torch.Tensor | None = None, *, num_frames: int | None = None,
                 emotion: torch.Tensor | None = None, intensity: torch.Tensor | None = None,
                 steps: int | None = None, eta: float | None = None, guidance_scale: float | None = None,
                 generator: torch.Generator | None = None,
                 temperature: float = 1.0, average: int = 1, sampler: str = "ddim") -> tuple[torch.Tensor, torch.Tensor]:
        """audio [B, S] at 16 kHz -> (blendshapes [B, T, 51], valid-mask [B, T]).

        ``temperature`` scales the starting noise of DDIM: 1 samples the learned distribution
        (diverse: blinks and gaze differ per seed), 0 starts every region from z_T = 0 and gives
        one central, deterministic animation per audio (closer to the average face).
        ``average`` > 1 draws that many samples per audio and returns their frame-wise mean: an
        estimate of the expected motion given the audio (what FBE rewards, docs/metrics.md), at
        ``average`` times the cost. ``sampler``: "ddim" or "dpmpp" (DPM-Solver++(2M), emodiffusion.diffusion).
        """
        if average < 1:
            raise ValueError(f"average must be >= 1, got {average}")
        if average > 1:
            B = audio.shape[0]
            rep = lambda v: None if v is None else v.repeat_interleave(average, dim=0)
            y, mask = self.generate(rep(audio), rep(lengths), num_frames=num_frames, emotion=rep(emotion),
                                    intensity=rep(intensity), steps=steps, eta=eta, guidance_scale=guidance_scale,
                                    generator=generator, temperature=temperature, sampler=sampler)
            return y.reshape(B, average, *y.shape[1:]).mean(1), mask[::average]
        was_training = self.training
        self.eval()
        try:
            cond, mask = self.audio_encoder(audio, lengths, num_frames)
            v = self.cfg.vae.vae
            scale = self.cfg.diffusion.guidance_scale if guidance_scale is None else guidance_scale
            latents = {}
            for part, denoiser in self.denoisers.items():
                prepared = denoiser.prepare(cond, mask)  # once per window, reused by every step

                def eps_fn(z_t, t, denoiser=denoiser, prepared=prepared):
                    out = denoiser.guided(z_t, t, prepared, None, emotion, intensity, scale)
                    return self.schedule.output_to_eps(z_t, t, out)
                shape = (audio.shape[0], v.latent_tokens, v.latent_dim)
                z_T = None
                if temperature != 1.0:
                    if temperature < 0:
                        raise ValueError(f"temperature must be >= 0, got {temperature}")
                    z_T = temperature * torch.randn(shape, generator=generator, device=audio.device, dtype=cond.dtype)
                z = sample(self.schedule, sampler, eps_fn, shape, steps=steps, eta=eta, generator=generator,
                           device=audio.device, dtype=cond.dtype, z_T=z_T)
                latents[part] = self.latent_norm[part].denormalize(z)
            return self.vae.decode(latents, mask), mask
        finally:
            self.train(was_training)


def upgrade_saved_config(config: dict) -> dict:
    """A saved model config from before a setting existed means the setting's old behaviour.

    VAE channel standardisation (``normalize``) came later; checkpoints without the key ran
    without it and have no statistics to load. ``denoiser.audio_attention`` too: "joint".
    """
    vae = config.get("vae", {}).get("vae")
    if isinstance(vae, dict) and "normalize" not in vae:
        config = {**config, "vae": {**config["vae"], "vae": {**vae, "normalize": False}}}
    den = config.get("denoiser")
    if isinstance(den, dict) and "audio_attention" not in den:  # before issue 14: every token saw every token
        config = {**config, "denoiser": {**den, "audio_attention": "joint"}}
    return config


def load_emodiffusion(path, *, device: str | torch.device = "cpu") -> EmoDiffusion:
    """The trained model written by ``emodiffusion train denoiser`` (``<out_dir>/emodiffusion``)."""
    from emodiffusion.checkpoint import load_module, read_sidecar

    meta = read_sidecar(path, kind="emodiffusion")
    model = EmoDiffusion(ModelConfig.from_json(upgrade_saved_config(meta["config"]), where=f"{path}: config"))
    load_module(path, model, kind="emodiffusion")
    return model.to(device).eval()
