"""The whole EmoDiffusion model: audio encoder, dual VAE, one denoiser per part, emotion adapter.

``generate`` runs the paper's inference: audio -> tau_theta -> a sampler (DDIM or DPM-Solver++,
emodiffusion.schedulers) in each part's latent space, with that part's epsilon_theta
(models/denoiser.py) -> the VAE decoders (with ``mouth_decoder_audio`` the mouth's also reads
tau_theta's frames) -> the parts merged into 51 channels. The audio side of each denoiser is
prepared once per window (``LatentDenoiser.prepare``) and reused by every sampling step.
"""

from __future__ import annotations

import torch
from torch import nn

from emodiffusion.models.adapter import EmotionAdapter
from emodiffusion.models.audio_encoder import build_audio_encoder
from emodiffusion.models.config import ModelConfig
from emodiffusion.models.denoiser import LatentDenoiser, guided_output
from emodiffusion.models.layers import inference_kernels
from emodiffusion.models.vae import DualVAE
from emodiffusion.schedulers import NoiseSchedule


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
        self.vae = DualVAE(cfg.vae, audio_dim=cfg.audio.out_dim)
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
    @inference_kernels()  # no all-valid padding masks (the fused kernels), the last block's read rows only (layers.py)
    def generate(self, audio: torch.Tensor, lengths: torch.Tensor | None = None, *, num_frames: int | None = None,
                 emotion: torch.Tensor | None = None, intensity: torch.Tensor | None = None,
                 steps: int | None = None, eta: float | None = None, guidance_scale: float | None = None,
                 generator: torch.Generator | None = None,
                 temperature: float = 1.0, average: int = 1, sampler: str = "ddim",
                 phones: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """audio [B, S] at 16 kHz -> (blendshapes [B, T, 51], valid-mask [B, T]).

        ``temperature`` scales the starting noise of DDIM: 1 samples the learned distribution
        (diverse: blinks and gaze differ per seed), 0 starts every region from z_T = 0 and gives
        one central, deterministic animation per audio (closer to the average face).
        ``average`` > 1 draws that many samples per audio and returns their frame-wise mean: an
        estimate of the expected motion given the audio (what FBE rewards, docs/metrics.md), at
        ``average`` times the cost. ``sampler``: "ddim" or "dpmpp" (DPM-Solver++(2M)),
        emodiffusion.schedulers.SAMPLERS. ``phones`` [B, T, 40]: with ``audio.phones``, the phone
        posteriors of each piece (cut from its whole clip's); None decodes each piece alone (once, whatever ``average``).
        """
        if average < 1:
            raise ValueError(f"average must be >= 1, got {average}")
        if average > 1:
            B = audio.shape[0]
            if phones is None and self.cfg.audio.phones:  # decoded once, not once per repeat
                phones = self.audio_encoder.batch_phones(audio, lengths, num_frames)
            rep = lambda v: None if v is None else v.repeat_interleave(average, dim=0)
            y, mask = self.generate(rep(audio), rep(lengths), num_frames=num_frames, emotion=rep(emotion),
                                    intensity=rep(intensity), steps=steps, eta=eta, guidance_scale=guidance_scale,
                                    generator=generator, temperature=temperature, sampler=sampler, phones=rep(phones))
            return y.reshape(B, average, *y.shape[1:]).mean(1), mask[::average]
        # eval mode for generation, each module's own mode restored after; skipped when already in
        # eval (a full .eval() / .train() pass over the modules costs 3 ms, about 3 % of a 10-s call)
        training = [m for m in self.modules() if m.training]
        if training:
            self.eval()
        try:
            if temperature < 0:
                raise ValueError(f"temperature must be >= 0, got {temperature}")
            cond, mask = self.audio_encoder(audio, lengths, num_frames, phones=phones)
            v = self.cfg.vae.vae
            shape = (audio.shape[0], v.latent_tokens, v.latent_dim)
            scale = self.cfg.diffusion.guidance_scale if guidance_scale is None else guidance_scale
            sample = dict(steps=steps, eta=eta, generator=generator, device=audio.device, dtype=cond.dtype)
            conditions = (emotion, intensity, scale)
            if self.cfg.denoiser.audio_attention == "audio_only" and (sampler == "dpmpp" or not (
                    self.cfg.diffusion.eta if eta is None else eta)):  # no noise drawn between the steps
                z = self._sample_regions_at_once(cond, mask, shape, sampler, temperature, conditions, sample)
            else:
                z = {part: self._sample_region(den, cond, mask, shape, sampler, temperature, conditions, sample)
                     for part, den in self.denoisers.items()}
            latents = {part: self.latent_norm[part].denormalize(z[part]) for part in self.denoisers}
            return self.vae.decode(latents, mask, cond), mask  # cond: the mouth decoder's audio, if it reads it
        finally:
            for m in training:
                m.training = True

    def _start(self, shape, temperature: float, sample: dict) -> torch.Tensor:
        """z_T = temperature * N(0, I), drawn as the samplers draw it (at temperature 1 the same values)."""
        return temperature * torch.randn(shape, generator=sample["generator"], device=sample["device"], dtype=sample["dtype"])

    def _sample_region(self, denoiser, cond, mask, shape, sampler, temperature, conditions, sample) -> torch.Tensor:
        prepared = denoiser.prepare(cond, mask)  # once per window, reused by every step
        emotion, intensity, scale = conditions

        def eps_fn(z_t, t):
            return self.schedule.output_to_eps(z_t, t, denoiser.guided(z_t, t, prepared, None, emotion, intensity, scale))
        return self.schedule.sample(sampler, eps_fn, shape, z_T=self._start(shape, temperature, sample), **sample)

    def _sample_regions_at_once(self, cond, mask, shape, sampler, temperature, conditions, sample) -> dict:
        """Every region in one sampling loop (audio_cache.RegionPair): the same starting noise, drawn
        region after region as ``_sample_region`` draws it, and the same steps to float rounding."""
        from emodiffusion.models.audio_cache import RegionPair  # only audio-only denoisers run it

        parts = list(self.denoisers)
        pair = RegionPair([self.denoisers[p] for p in parts])
        paired = pair.prepare([self.denoisers[p].prepare(cond, mask) for p in parts])
        emotion, intensity, scale = conditions
        conditioned = self.denoisers[parts[0]].emotion is not None

        def eps_fn(z_t, t):
            out = guided_output(pair.denoise, z_t, t, paired, emotion, intensity, scale, conditioned)
            return self.schedule.output_to_eps(z_t, t, out)
        starts = [self._start(shape, temperature, sample) for _ in parts]
        both = (shape[0], len(parts), *shape[1:])
        z = self.schedule.sample(sampler, eps_fn, both, z_T=torch.stack(starts, dim=1), **sample)
        return {p: z[:, r] for r, p in enumerate(parts)}


def upgrade_saved_config(config: dict) -> dict:
    """A saved model config from before a setting existed means the setting's old behaviour.

    VAE channel standardisation (``normalize``) came later; checkpoints without the key ran
    without it and have no statistics to load. ``denoiser.audio_attention`` too: "joint"; and
    ``audio.mel_norm``: "fixed" (the one log-mel map there was); ``audio.phones``: false (and ``mel_dropout`` 0).
    """
    vae = config.get("vae", {}).get("vae")
    if isinstance(vae, dict) and "normalize" not in vae:
        config = {**config, "vae": {**config["vae"], "vae": {**vae, "normalize": False}}}
    den = config.get("denoiser")
    if isinstance(den, dict) and "audio_attention" not in den:  # before issue 14: every token saw every token
        config = {**config, "denoiser": {**den, "audio_attention": "joint"}}
    audio = config.get("audio")
    if isinstance(audio, dict):  # keys it lacks take their old behaviour; those it has are kept
        config = {**config, "audio": {"mel_norm": "fixed", "phones": False, "mel_dropout": 0.0, **audio}}
    return config


def load_emodiffusion(path, *, device: str | torch.device = "cpu") -> EmoDiffusion:
    """The trained model written by ``emodiffusion train denoiser`` (``<out_dir>/emodiffusion``)."""
    from emodiffusion.checkpoint import load_module, read_sidecar

    meta = read_sidecar(path, kind="emodiffusion")
    model = EmoDiffusion(ModelConfig.from_json(upgrade_saved_config(meta["config"]), where=f"{path}: config"))
    load_module(path, model, kind="emodiffusion")
    return model.to(device).eval()
