"""The facial-motion VAE (one per face region) and the dual VAE that holds both.

Encoder: frames -> Linear to d, prepend learnable distribution tokens (n for mu, n for log sigma),
a skip transformer over [tokens, frames] with the padded frames masked out, read mu and log sigma
at the token positions, reparameterise to z [B, n, d].
Decoder: L zero queries plus positional encoding, cross-attending to z, skip transformer, Linear
back to the channels. With ``audio_dim`` (the mouth with ``mouth_decoder_audio``, issue 12) each
query also gets its frame's audio embedding through a Linear that starts at zero, so the decoder
can place the mouth frame by frame from the speech while z carries what the audio does not say;
at zero it is exactly the audio-free decoder.
"""

from __future__ import annotations

import torch
from torch import nn

from emodiffusion.blendshapes import NUM_CHANNELS, FaceRegions
from emodiffusion.models.config import DualVAEConfig, VAEConfig
from emodiffusion.models.layers import SinusoidalPositionalEncoding, SkipTransformerDecoder, SkipTransformerEncoder
from emodiffusion.models.losses import kl_to_standard_normal, reconstruction_loss


class MotionVAE(nn.Module):
    """A transformer VAE over [B, L, channels] motion with a latent z [B, n, d]."""

    def __init__(self, channels: int, cfg: VAEConfig, audio_dim: int = 0):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        self.channels = channels
        d, n = cfg.latent_dim, cfg.latent_tokens
        self.input_proj = nn.Linear(channels, d)
        self.audio_in = None
        if audio_dim:  # skip_init draws no random numbers: every other weight starts as without audio
            self.audio_in = torch.nn.utils.skip_init(nn.Linear, audio_dim, d)
            nn.init.zeros_(self.audio_in.weight)  # starts as the audio-free decoder
            nn.init.zeros_(self.audio_in.bias)
        # mu tokens then log-variance tokens (MLD's "distribution tokens")
        self.distribution_tokens = nn.Parameter(torch.randn(2 * n, d) * 0.02)
        self.pos = SinusoidalPositionalEncoding(d)
        self.encoder = SkipTransformerEncoder(d, cfg.transformer)
        self.decoder = SkipTransformerDecoder(d, cfg.transformer)
        self.unpack = nn.Linear(d, cfg.memory_tokens * d) if cfg.memory_tokens else None
        # per-channel standardisation (fitted on the training set by set_channel_stats; saved)
        if cfg.normalize:
            self.register_buffer("channel_mean", torch.zeros(channels))
            self.register_buffer("channel_std", torch.ones(channels))
        self.output_proj = nn.Linear(d, channels)

    @torch.no_grad()
    def set_channel_stats(self, frames: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Fit the standardisation to motion [B, L, C] (valid frames only); nothing to fit when it is off."""
        if not self.cfg.normalize:
            return
        x = frames.reshape(-1, self.channels) if mask is None else frames[mask]
        if x.shape[0] < 2:
            raise ValueError(f"need at least 2 valid frames to fit channel statistics, got {x.shape[0]}")
        self.channel_mean.copy_(x.mean(0))
        self.channel_std.copy_(x.std(0).clamp_min(self.cfg.std_floor))

    def standardize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.channel_mean) / self.channel_std if self.cfg.normalize else x

    def destandardize(self, y: torch.Tensor) -> torch.Tensor:
        """The inverse of ``standardize``: standardised units back to blendshape units."""
        return y * self.channel_std + self.channel_mean if self.cfg.normalize else y

    def _check_input(self, x: torch.Tensor, mask: torch.Tensor | None) -> None:
        if x.ndim != 3 or x.shape[-1] != self.channels:
            raise ValueError(f"VAE input must be [batch, frames, {self.channels}], got {list(x.shape)}")
        if mask is not None and mask.shape != x.shape[:2]:
            raise ValueError(f"mask must be [batch, frames] = {list(x.shape[:2])}, got {list(mask.shape)}")

    def encode_distribution(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Motion [B, L, C] -> (mu, logvar), each [B, n, d]."""
        self._check_input(x, mask)
        B, n = x.shape[0], self.cfg.latent_tokens
        tokens = self.distribution_tokens.unsqueeze(0).expand(B, -1, -1)
        h = self.pos(torch.cat([tokens, self.input_proj(self.standardize(x))], dim=1))
        full_mask = None
        if mask is not None:
            full_mask = torch.cat([mask.new_ones(B, 2 * n), mask], dim=1)
        h = self.encoder(h, full_mask)
        return h[:, :n], h[:, n:2 * n]

    def encode(self, x: torch.Tensor, mask: torch.Tensor | None = None, *, sample: bool = True,
               generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(z, mu, logvar); ``sample=False`` returns z = mu (deterministic, for the diffusion targets)."""
        mu, logvar = self.encode_distribution(x, mask)
        if not sample:
            return mu, mu, logvar
        std = torch.exp(0.5 * logvar)
        eps = torch.randn(std.shape, generator=generator, device=std.device, dtype=std.dtype)
        return mu + std * eps, mu, logvar

    def decode(self, z: torch.Tensor, mask: torch.Tensor, audio: torch.Tensor | None = None) -> torch.Tensor:
        """z [B, n, d] and a valid-mask [B, L] (its width sets L) -> motion [B, L, C]; ``audio``
        [B, L, audio_dim]: the audio embedding of each frame, for a decoder built with audio_dim
        (None there decodes from z alone, as the VAE stage trains it).

        Padded frames come out as zeros; they never influence the valid ones (they are masked
        as keys in the queries' self-attention).
        """
        if z.ndim != 3 or z.shape[1:] != (self.cfg.latent_tokens, self.cfg.latent_dim):
            raise ValueError(f"z must be [batch, {self.cfg.latent_tokens}, {self.cfg.latent_dim}], got {list(z.shape)}")
        if mask.ndim != 2 or mask.shape[0] != z.shape[0]:
            raise ValueError(f"mask must be [batch={z.shape[0]}, frames], got {list(mask.shape)}")
        queries = z.new_zeros(z.shape[0], mask.shape[1], self.cfg.latent_dim)
        if audio is not None:
            if self.audio_in is None:
                raise ValueError("this decoder was built without audio (audio_dim 0); pass audio=None")
            if audio.shape[:2] != mask.shape:
                raise ValueError(f"audio must be [batch, frames] = {list(mask.shape)} by dim, got {list(audio.shape)}")
            queries = queries + self.audio_in(audio)
        queries = self.pos(queries)
        memory = z if self.unpack is None else self.unpack(z).reshape(z.shape[0], -1, self.cfg.latent_dim)
        h = self.decoder(queries, memory, mask)
        y = self.destandardize(self.output_proj(h))
        return y * mask.unsqueeze(-1).to(h.dtype)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None, *, generator: torch.Generator | None = None):
        if mask is None:
            mask = torch.ones(x.shape[:2], dtype=torch.bool, device=x.device)
        z, mu, logvar = self.encode(x, mask, sample=self.training, generator=generator)
        return self.decode(z, mask), mu, logvar

    def reconstruction_loss(self, recon: torch.Tensor, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """The configured reconstruction loss of motion ``recon`` against ``x`` (both [B, L, C],
        in blendshape units) over valid frames, measured in standardised units."""
        return reconstruction_loss(self.standardize(recon), self.standardize(x), mask, self.cfg.rec_loss)

    def loss(self, x: torch.Tensor, mask: torch.Tensor | None = None, *,
             generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """{"rec", "kl", "total"}: reconstruction over valid frames, KL, and their weighted sum."""
        if mask is None:
            mask = torch.ones(x.shape[:2], dtype=torch.bool, device=x.device)
        recon, mu, logvar = self(x, mask, generator=generator)
        rec = self.reconstruction_loss(recon, x, mask)
        kl = kl_to_standard_normal(mu, logvar)
        return {"rec": rec, "kl": kl, "total": self.cfg.rec_weight * rec + self.cfg.kl_weight * kl}


class DualVAE(nn.Module):
    """Upper-face and mouth VAEs over the 51 channels (``mode="dual"``), or one VAE over all
    51 (``mode="single"``, the ablation). Latents are dicts keyed by part name."""

    def __init__(self, cfg: DualVAEConfig, audio_dim: int = 0):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        self.regions = FaceRegions.from_upper_names(cfg.upper_names)
        if cfg.mode == "dual":
            if cfg.mouth_decoder_audio and not audio_dim:
                raise ValueError("model.vae.mouth_decoder_audio needs the audio embedding's size (audio_dim)")
            self.parts = nn.ModuleDict({
                "upper": MotionVAE(len(self.regions.upper), cfg.vae),
                "mouth": MotionVAE(len(self.regions.mouth), cfg.vae, audio_dim if cfg.mouth_decoder_audio else 0),
            })
        else:
            self.parts = nn.ModuleDict({"full": MotionVAE(NUM_CHANNELS, cfg.vae)})

    @property
    def part_names(self) -> tuple[str, ...]:
        return tuple(self.parts.keys())

    def split(self, frames: torch.Tensor) -> dict[str, torch.Tensor]:
        """[B, L, 51] -> {part: [B, L, channels of that part]}."""
        if frames.shape[-1] != NUM_CHANNELS:
            raise ValueError(f"expected {NUM_CHANNELS} blendshape channels, got {frames.shape[-1]}")
        if self.cfg.mode == "single":
            return {"full": frames}
        upper, mouth = self.regions.split(frames)
        return {"upper": upper, "mouth": mouth}

    def set_channel_stats(self, frames: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Fit every part's standardisation to training motion [B, L, 51]."""
        for name, x in self.split(frames).items():
            self.parts[name].set_channel_stats(x, mask)

    def merge(self, parts: dict[str, torch.Tensor]) -> torch.Tensor:
        """The inverse of ``split``: {part: [B, L, channels]} -> [B, L, 51]."""
        if self.cfg.mode == "single":
            return parts["full"]
        upper, mouth = parts["upper"], parts["mouth"]
        out = upper.new_zeros(upper.shape[:-1] + (NUM_CHANNELS,))
        out[..., list(self.regions.upper)] = upper
        out[..., list(self.regions.mouth)] = mouth
        return out

    def encode(self, frames: torch.Tensor, mask: torch.Tensor | None = None, *, sample: bool = False,
               generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """[B, L, 51] -> {part: z [B, n, d]} (the mean unless ``sample``)."""
        return {name: self.parts[name].encode(x, mask, sample=sample, generator=generator)[0]
                for name, x in self.split(frames).items()}

    def decode(self, latents: dict[str, torch.Tensor], mask: torch.Tensor, audio: torch.Tensor | None = None) -> torch.Tensor:
        """{part: z} and a valid-mask [B, L] -> [B, L, 51]; ``audio`` [B, L, dim] goes to the parts
        whose decoder reads it (the mouth with mouth_decoder_audio) and is ignored by the others."""
        missing = [p for p in self.part_names if p not in latents]
        if missing:
            raise KeyError(f"decode needs latents for {', '.join(missing)}")
        return self.merge({name: self.parts[name].decode(latents[name], mask, audio if self.reads_audio(name) else None)
                           for name in self.part_names})

    def reads_audio(self, part: str) -> bool:
        """Whether that part's decoder takes the audio embedding of each frame."""
        return self.parts[part].audio_in is not None

    def loss(self, frames: torch.Tensor, mask: torch.Tensor | None = None, *,
             generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Per-part losses ("upper/rec", "upper/kl", ...) and "total", their sum."""
        out: dict[str, torch.Tensor] = {}
        total = frames.new_zeros(())
        for name, x in self.split(frames).items():
            part = self.parts[name].loss(x, mask, generator=generator)
            for key, value in part.items():
                out[f"{name}/{key}"] = value
            total = total + part["total"]
        out["total"] = total
        return out
