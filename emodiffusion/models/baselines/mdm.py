"""MDM-style diffusion in raw blendshape space (the paper's "FacialDiffusion [34]" comparison).

As in MDM (Tevet et al., ICLR 2023, its "trans_enc" variant) one transformer encoder reads
    [timestep token, audio tokens (T), noisy frame tokens (T)]
and the clean motion x0 is read at the frame positions (MDM predicts x0, not the noise), under a
cosine noise schedule. MDM's condition is one text token; here it is the per-frame audio, so the
audio tokens are a second sequence sharing the frames' positional encoding (frame k of the audio
and frame k of the motion get the same position) and told apart by a learned type embedding.

Classifier-free guidance on the audio is optional (MDM uses it on the text): with
``cond_drop_prob > 0`` a clip's audio tokens are replaced by a learned null token in training,
and ``guidance_scale != 1`` mixes the conditional and unconditional predictions at sampling.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from emodiffusion.models.audio_encoder import build_audio_encoder
from emodiffusion.models.baselines.common import (NUM_CHANNELS, BaselineConfigMixin, RawDiffusion,
                                                  RawDiffusionConfig, audio_condition, check, check_motion,
                                                  check_positive_int, from_diffusion_space, plain_transformer,
                                                  to_diffusion_space, zero_padding)
from emodiffusion.models.losses import motion_loss
from emodiffusion.models.config import AudioEncoderConfig
from emodiffusion.models.layers import SinusoidalPositionalEncoding, TimestepEmbedding

TYPE_TIME, TYPE_AUDIO, TYPE_MOTION = 0, 1, 2


@dataclass
class MDMConfig(BaselineConfigMixin):
    audio: AudioEncoderConfig = field(default_factory=AudioEncoderConfig)
    d_model: int = 128
    layers: int = 4
    heads: int = 4
    ff_dim: int = 256
    dropout: float = 0.0              # off by default: on the CPU it makes steps several times slower
    activation: str = "gelu"
    diffusion: RawDiffusionConfig = field(default_factory=RawDiffusionConfig)
    velocity_weight: float = 0.0     # MDM's geometric velocity loss, on x0
    cond_drop_prob: float = 0.0      # audio dropped (null token) for classifier-free guidance
    guidance_scale: float = 1.0      # 1 = plain conditional sampling

    def validate(self, where: str = "mdm") -> None:
        self.audio.validate(f"{where}.audio")
        for name in ("d_model", "layers", "heads", "ff_dim"):
            check_positive_int(getattr(self, name), f"{where}.{name}")
        check(self.d_model % self.heads == 0, f"{where}.heads", f"must divide d_model={self.d_model}")
        check(0.0 <= self.dropout < 1.0, f"{where}.dropout", f"must be in [0, 1), got {self.dropout!r}")
        check(self.activation in ("gelu", "relu"), f"{where}.activation", f"must be 'gelu' or 'relu', got {self.activation!r}")
        self.diffusion.validate(f"{where}.diffusion")
        check(self.velocity_weight >= 0, f"{where}.velocity_weight", "must be >= 0")
        check(0.0 <= self.cond_drop_prob <= 1.0, f"{where}.cond_drop_prob", "must be in [0, 1]")
        check(self.guidance_scale == 1.0 or self.cond_drop_prob > 0, f"{where}.guidance_scale",
              "guidance needs an unconditional model: set cond_drop_prob > 0 too")


class MDMBaseline(nn.Module):
    kind = "mdm"
    stages = ("main",)

    def __init__(self, cfg: MDMConfig | None = None):
        super().__init__()
        cfg = cfg or MDMConfig()
        cfg.validate()
        self.cfg = cfg
        d = cfg.d_model
        self.audio_encoder = build_audio_encoder(cfg.audio)
        self.audio_proj = nn.Linear(cfg.audio.out_dim, d)
        self.null_audio = nn.Parameter(torch.zeros(d))
        self.motion_in = nn.Linear(NUM_CHANNELS, d)
        self.timestep = TimestepEmbedding(d)
        self.token_type = nn.Embedding(3, d)
        self.pos = SinusoidalPositionalEncoding(d)
        self.transformer = plain_transformer(d, cfg.layers, cfg.heads, cfg.ff_dim, cfg.dropout, cfg.activation)
        self.head = nn.Linear(d, NUM_CHANNELS)
        self.diffusion = RawDiffusion(cfg.diffusion)

    def trainable(self, stage: str = "main") -> nn.Module:
        if stage != "main":
            raise ValueError(f"{self.kind} has one training stage ('main'), not {stage!r}")
        return self

    def denoise(self, x_t: torch.Tensor, t: torch.Tensor, cond: torch.Tensor, mask: torch.Tensor,
                drop: torch.Tensor | None = None) -> torch.Tensor:
        """x_t [B, L, 51] (diffusion space), t [B], audio [B, L, audio_dim] -> x0 estimate [B, L, 51].

        ``drop`` [B] bool replaces those clips' audio by the null token (guidance / dropout).
        """
        B, L, _ = x_t.shape
        audio = self.audio_proj(cond)
        if drop is not None:
            audio = torch.where(drop[:, None, None], self.null_audio.expand_as(audio), audio)
        types = self.token_type.weight
        time_tok = self.timestep(t) + types[TYPE_TIME]
        audio_tok = self.pos(audio) + types[TYPE_AUDIO]
        motion_tok = self.pos(self.motion_in(x_t)) + types[TYPE_MOTION]
        tokens = torch.cat([time_tok, audio_tok, motion_tok], dim=1)
        valid = torch.cat([mask.new_ones(B, 1), mask, mask], dim=1)
        h = self.transformer(tokens, src_key_padding_mask=~valid)
        return zero_padding(self.head(h[:, 1 + L:]), mask)

    def forward(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        target = batch["blendshapes"]
        check_motion(target, "batch['blendshapes']")
        cond, mask = audio_condition(self.audio_encoder, batch)
        x0 = zero_padding(to_diffusion_space(target), mask)
        t, x_t = self.diffusion.training_draw(x0, generator)
        x_t = zero_padding(x_t, mask)
        drop = None
        if self.cfg.cond_drop_prob > 0 and self.training:
            drop = torch.rand(x0.shape[0], generator=generator, device=x0.device) < self.cfg.cond_drop_prob
        x0_hat = self.denoise(x_t, t, cond, mask, drop)
        return motion_loss(x0_hat, x0, mask, self.cfg.velocity_weight, "x0_mse")

    @torch.no_grad()
    def generate(self, audio: torch.Tensor, lengths: torch.Tensor | None = None, *, num_frames: int | None = None,
                 steps: int | None = None, generator: torch.Generator | None = None,
                 phones: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """audio [B, S] at 16 kHz -> (blendshapes [B, T, 51], valid-mask [B, T]); noise from ``generator``."""
        was_training = self.training
        self.eval()
        try:
            cond, mask = self.audio_encoder(audio, lengths, num_frames, phones=phones)  # phones: a phone front end's
            B, L = mask.shape
            scale = self.cfg.guidance_scale

            def x0_fn(x_t, t):
                x_t = zero_padding(x_t, mask)
                x0 = self.denoise(x_t, t, cond, mask)
                if scale != 1.0:
                    uncond = self.denoise(x_t, t, cond, mask, torch.ones(B, dtype=torch.bool, device=mask.device))
                    x0 = uncond + scale * (x0 - uncond)
                return x0

            x0 = self.diffusion.sample(x0_fn, (B, L, NUM_CHANNELS), steps=steps, generator=generator,
                                       device=cond.device, dtype=cond.dtype)
            return zero_padding(from_diffusion_space(x0), mask), mask
        finally:
            self.train(was_training)
