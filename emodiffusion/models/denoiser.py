"""epsilon_theta: the conditional latent denoiser of one face region (``LatentDenoiser``).

    ``concat`` (the paper's choice): one skip transformer encoder over
        [z tokens (n), timestep token, (emotion token), audio tokens (T)]
    with the padded audio frames masked out; the noise estimate is read at the z positions.
    ``cross``: the z and timestep (and emotion) tokens are the queries of a skip transformer decoder
    that cross-attends to the audio tokens as memory.

Emotion conditioning is optional (audio-only is the default): a token from the label and the
intensity (``EmotionEmbedding``), with a learned "null" token used for unlabelled clips, for
condition dropout in training, and for the unconditional branch of classifier-free guidance
(``guided_output``). The audio side of a call is prepared once per window (``prepare``) and
reused by every sampling step; with ``audio_attention = "audio_only"`` its keys and values too
(models/audio_cache.py). The whole model, which runs one of these per region, is models/emodiffusion.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from emodiffusion.emotions import NUM_EMOTIONS
from emodiffusion.models.config import DenoiserConfig
from emodiffusion.models.layers import SinusoidalPositionalEncoding, SkipTransformerDecoder, SkipTransformerEncoder, TimestepEmbedding
from emodiffusion.schedulers import classifier_free_guidance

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
            h = self.transformer(seq, mask, blocked, keep=self.latent_tokens)  # only z's rows are read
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
