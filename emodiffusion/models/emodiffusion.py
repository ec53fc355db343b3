"""The whole EmoDiffusion model: audio encoder, dual VAE, one denoiser per part, emotion adapter.

``generate`` runs the paper's inference: audio -> tau_theta -> a sampler (DDIM or DPM-Solver++,
emodiffusion.schedulers) in each part's latent space -> the VAE decoders (with
``mouth_decoder_audio`` the mouth's also reads tau_theta's frames) -> the parts merged into
51 channels. The audio side of each denoiser is prepared once per window (``LatentDenoiser.prepare``)
and reused by every sampling step.

epsilon_theta, the conditional latent denoiser of one face region (``LatentDenoiser``), is
defined here too:

    ``concat`` (the paper's choice): one skip transformer encoder over
        [z tokens (n), timestep token, (emotion token), audio tokens (T)]
    with the padded audio frames masked out; the noise estimate is read at the z positions.
    ``cross``: the z and timestep (and emotion) tokens are the queries of a skip transformer decoder
    that cross-attends to the audio tokens as memory.

    Emotion conditioning is optional (audio-only is the default): a token from the label and the
    intensity, with a learned "null" token used for unlabelled clips, for condition dropout in
    training, and for the unconditional branch of classifier-free guidance.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from emodiffusion.emotions import NUM_EMOTIONS
from emodiffusion.models.adapter import EmotionAdapter
from emodiffusion.models.audio_encoder import build_audio_encoder
from emodiffusion.models.config import DenoiserConfig, ModelConfig
from emodiffusion.models.layers import (SinusoidalPositionalEncoding, SkipTransformerDecoder, inference_kernels,
                                        SkipTransformerEncoder, TimestepEmbedding)
from emodiffusion.models.vae import DualVAE
from emodiffusion.schedulers import NoiseSchedule, classifier_free_guidance

NULL_EMOTION = -1  # the label of "no emotion given" (the dataset's value for unlabelled clips)


@dataclass
class PreparedAudio:
    """What ``LatentDenoiser.prepare`` computes once per window: audio tokens [B, T, d] (projected,
    positions encoded) and their valid-mask [B, T] (None: no padding)."""

    tokens: torch.Tensor
    mask: torch.Tensor | None
    cache: list | None = None  # audio_attention "audio_only": per block (keys, values), models/audio_cache.py

    def twice(self) -> "PreparedAudio":
        """The batch repeated (the conditional and unconditional halves of guidance)."""
        two = lambda t: torch.cat([t, t])  # noqa: E731
        return PreparedAudio(two(self.tokens), None if self.mask is None else two(self.mask),
                             None if self.cache is None else [(two(k), two(v)) for k, v in self.cache])


class EmotionEmbedding(nn.Module):
    """(label [B] in -1..8, intensity [B]) -> token [B, 1, d]; label -1 gives the null token.

    ``emotion`` may instead be soft: float weights [B, 9] over the emotions (rows summing to 1),
    giving the same weighting of the label embeddings (how a read or blended emotion conditions
    the model, docs/inference.md); a one-hot row equals its hard label.
    """

    def __init__(self, dim: int):
        super().__init__()
        self.labels = nn.Embedding(NUM_EMOTIONS + 1, dim)  # the last row is the null condition
        self.intensity = nn.Linear(1, dim)

    def forward(self, emotion: torch.Tensor, intensity: torch.Tensor | None) -> torch.Tensor:
        if emotion.is_floating_point():
            return self._soft(emotion, intensity)
        if int(emotion.min()) < NULL_EMOTION or int(emotion.max()) >= NUM_EMOTIONS:
            raise ValueError(f"emotion labels must be in -1..{NUM_EMOTIONS - 1}, got {emotion.tolist()}")
        is_null = emotion == NULL_EMOTION
        idx = torch.where(is_null, torch.full_like(emotion, NUM_EMOTIONS), emotion)
        tok = self.labels(idx)
        if intensity is not None:
            level = self.intensity(intensity.to(tok.dtype).unsqueeze(-1))
            tok = tok + level * (~is_null).unsqueeze(-1).to(tok.dtype)
        return tok.unsqueeze(1)

    def _soft(self, weights: torch.Tensor, intensity: torch.Tensor | None) -> torch.Tensor:
        if weights.ndim != 2 or weights.shape[1] != NUM_EMOTIONS:
            raise ValueError(f"soft emotion weights must be [batch, {NUM_EMOTIONS}], got {list(weights.shape)}")
        if bool((weights < 0).any()) or not torch.allclose(weights.sum(1), torch.ones(()), atol=1e-4):
            raise ValueError("soft emotion weights must be >= 0 and sum to 1 per row")
        tok = weights.to(self.labels.weight.dtype) @ self.labels.weight[:NUM_EMOTIONS]
        if intensity is not None:
            tok = tok + self.intensity(intensity.to(tok.dtype).unsqueeze(-1))
        return tok.unsqueeze(1)


class LatentDenoiser(nn.Module):
    """Predicts the noise in z_t [B, n, d] given t [B] and audio tokens [B, T, audio_dim]."""

    def __init__(self, latent_tokens: int, latent_dim: int, audio_dim: int, cfg: DenoiserConfig):
        super().__init__()
        cfg.validate(latent_dim)
        self.cfg = cfg
        self.latent_tokens, self.latent_dim = latent_tokens, latent_dim
        d = latent_dim
        self.latent_proj = nn.Linear(d, d)
        self.audio_proj = nn.Linear(audio_dim, d)
        self.timestep = TimestepEmbedding(d)
        self.emotion = EmotionEmbedding(d) if cfg.emotion_conditioning else None
        self.pos = SinusoidalPositionalEncoding(d)
        if cfg.fusion == "concat":
            self.transformer = SkipTransformerEncoder(d, cfg.transformer)
        else:
            self.transformer = SkipTransformerDecoder(d, cfg.transformer)
        self.output_proj = nn.Linear(d, d)

    @property
    def num_prefix(self) -> int:
        """Tokens before the audio: z tokens, the timestep, and the emotion token if any."""
        return self.latent_tokens + 1 + (self.emotion is not None)

    def prepare(self, audio: torch.Tensor, audio_mask: torch.Tensor | None = None, *,
                cached: bool = True) -> PreparedAudio:
        """The audio side of a call, computed once per window and reused by every sampling step:
        the projected audio tokens with their positional encoding, and with audio_attention
        "audio_only" (and ``cached``) their keys and values at every block. The mask goes along;
        while generating the transformer drops it when nothing is padded (layers.inference_kernels)."""
        if audio.ndim != 3:
            raise ValueError(f"audio tokens must be [batch, frames, dim], got {list(audio.shape)}")
        if audio_mask is not None and audio_mask.shape != audio.shape[:2]:
            raise ValueError(f"audio_mask must be {list(audio.shape[:2])}, got {list(audio_mask.shape)}")
        # positions after the prefix (concat) or from 0 (cross): sinusoids are exact per position
        offset = self.num_prefix if self.cfg.fusion == "concat" else 0
        tokens = self.pos(self.audio_proj(audio), offset)
        cache = None
        if self.cfg.audio_attention == "audio_only" and cached:
            from emodiffusion.models.audio_cache import audio_stream  # only this option runs it

            cache = audio_stream(self.transformer, tokens, audio_mask)
        return PreparedAudio(tokens, audio_mask, cache)

    def forward(self, z_t: torch.Tensor, t: torch.Tensor, audio: torch.Tensor,
                audio_mask: torch.Tensor | None = None, emotion: torch.Tensor | None = None,
                intensity: torch.Tensor | None = None) -> torch.Tensor:
        return self.denoise(z_t, t, self.prepare(audio, audio_mask), emotion, intensity)

    def prefix_tokens(self, z_t: torch.Tensor, t: torch.Tensor, emotion: torch.Tensor | None = None,
                      intensity: torch.Tensor | None = None) -> torch.Tensor:
        """The tokens before the audio [B, num_prefix, d]: z, the timestep and the emotion, with positions."""
        B = z_t.shape[0]
        if z_t.shape[1:] != (self.latent_tokens, self.latent_dim):
            raise ValueError(f"z_t must be [batch, {self.latent_tokens}, {self.latent_dim}], got {list(z_t.shape)}")
        prefix = [self.latent_proj(z_t), self.timestep(t)]
        if self.emotion is not None:
            if emotion is None:
                emotion = torch.full((B,), NULL_EMOTION, dtype=torch.long, device=z_t.device)
            prefix.append(self.emotion(emotion, intensity))
        elif emotion is not None and bool((emotion != NULL_EMOTION).any()):
            raise ValueError("this denoiser was built without emotion conditioning; pass emotion=None")
        return self.pos(torch.cat(prefix, dim=1))

    def denoise(self, z_t: torch.Tensor, t: torch.Tensor, audio: PreparedAudio,
                emotion: torch.Tensor | None = None, intensity: torch.Tensor | None = None) -> torch.Tensor:
        """The model output for z_t given audio from ``prepare``."""
        B = z_t.shape[0]
        if audio.tokens.shape[0] != B:
            raise ValueError(f"audio tokens must be [batch={B}, frames, dim], got {list(audio.tokens.shape)}")
        prefix = self.prefix_tokens(z_t, t, emotion, intensity)
        audio_mask = audio.mask
        if audio.cache is not None:
            from emodiffusion.models.audio_cache import prefix_through_stack

            h = prefix_through_stack(self.transformer, prefix, audio.cache, audio_mask)
        elif self.cfg.fusion == "concat":
            seq = torch.cat([prefix, audio.tokens], dim=1)
            mask = None
            if audio_mask is not None:
                mask = torch.cat([audio_mask.new_ones(B, prefix.shape[1]), audio_mask], dim=1)
            blocked = None
            if self.cfg.audio_attention == "audio_only":
                from emodiffusion.models.audio_cache import audio_only_mask

                blocked = audio_only_mask(prefix.shape[1], audio.tokens.shape[1], seq.device)
            h = self.transformer(seq, mask, blocked)
        else:
            h = self.transformer(prefix, audio.tokens, None, audio_mask)
        return self.output_proj(h[:, :self.latent_tokens])

    def drop_conditions(self, emotion: torch.Tensor, *, generator: torch.Generator | None = None) -> torch.Tensor:
        """Training-time condition dropout for classifier-free guidance: labels -> -1 w.p. cond_drop_prob."""
        if self.emotion is None or self.cfg.cond_drop_prob <= 0:
            return emotion
        drop = torch.rand(emotion.shape, generator=generator, device=emotion.device) < self.cfg.cond_drop_prob
        return torch.where(drop, torch.full_like(emotion, NULL_EMOTION), emotion)

    def guided(self, z_t: torch.Tensor, t: torch.Tensor, audio: torch.Tensor | PreparedAudio,
               audio_mask: torch.Tensor | None = None, emotion: torch.Tensor | None = None,
               intensity: torch.Tensor | None = None, scale: float = 1.0) -> torch.Tensor:
        """The noise estimate with classifier-free guidance on the emotion (scale 1 = plain).
        ``audio``: raw audio tokens (with ``audio_mask``) or the result of ``prepare``."""
        if not isinstance(audio, PreparedAudio):
            audio = self.prepare(audio, audio_mask)
        return guided_output(self.denoise, z_t, t, audio, emotion, intensity, scale, self.emotion is not None)


def guided_output(denoise, z_t: torch.Tensor, t: torch.Tensor, audio, emotion: torch.Tensor | None,
                  intensity: torch.Tensor | None, scale: float, conditioned: bool) -> torch.Tensor:
    """Classifier-free guidance on the emotion with ``denoise(z_t, t, audio, emotion, intensity)``
    (one denoiser, or both regions at once: audio_cache.RegionPair); batch first in every argument.
    A plain call where there is nothing to guide (no emotion module or label, or scale 1)."""
    if not conditioned or emotion is None or scale == 1.0:
        return denoise(z_t, t, audio, emotion, intensity)
    if emotion.is_floating_point():  # soft weights cannot be batched with null labels
        eps_cond = denoise(z_t, t, audio, emotion, intensity)
        null = torch.full((emotion.shape[0],), NULL_EMOTION, dtype=torch.long, device=emotion.device)
        return classifier_free_guidance(eps_cond, denoise(z_t, t, audio, null, intensity), scale)
    null = torch.full_like(emotion, NULL_EMOTION)
    both = denoise(torch.cat([z_t, z_t]), torch.cat([t, t]), audio.twice(), torch.cat([emotion, null]),
                   None if intensity is None else torch.cat([intensity, intensity]))
    eps_cond, eps_uncond = both.chunk(2)
    return classifier_free_guidance(eps_cond, eps_uncond, scale)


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
    @inference_kernels()  # no all-valid padding masks while generating: the fused kernels (layers.py)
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
