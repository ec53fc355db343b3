"""FaceDiffuser-style diffusion: audio encoder + GRU decoder in raw blendshape space.

As in FaceDiffuser (Stan et al., MIG 2023): per frame, the noisy motion (projected) is
concatenated with the audio embedding of that frame and the diffusion step embedding, a GRU runs
over the whole clip in one pass, and a linear head predicts the clean motion x0 (not the noise),
under a cosine schedule. FaceDiffuser's audio encoder is HuBERT and it adds a speaker-style
one-hot; here the audio comes from the project's shared front end and there is no speaker input
(the corpus's test speakers may be unseen), so the comparison is on the motion model alone.

The GRU runs on packed sequences, so a clip's padding never reaches its valid frames even in the
bidirectional variant.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from emodiffusion.models.audio_encoder import build_audio_encoder
from emodiffusion.models.baselines.common import (NUM_CHANNELS, BaselineConfigMixin, RawDiffusion,
                                                  RawDiffusionConfig, audio_condition, check, check_motion,
                                                  check_positive_int, from_diffusion_space, to_diffusion_space,
                                                  zero_padding)
from emodiffusion.models.losses import motion_loss
from emodiffusion.models.config import AudioEncoderConfig
from emodiffusion.models.layers import TimestepEmbedding


@dataclass
class FaceDiffuserConfig(BaselineConfigMixin):
    audio: AudioEncoderConfig = field(default_factory=AudioEncoderConfig)
    d_model: int = 128
    gru_layers: int = 2
    bidirectional: bool = False
    dropout: float = 0.0             # between GRU layers (off: see faceformer.py)
    diffusion: RawDiffusionConfig = field(default_factory=lambda: RawDiffusionConfig(train_steps=500))
    velocity_weight: float = 0.0

    def validate(self, where: str = "facediffuser") -> None:
        self.audio.validate(f"{where}.audio")
        check_positive_int(self.d_model, f"{where}.d_model")
        check_positive_int(self.gru_layers, f"{where}.gru_layers")
        check(isinstance(self.bidirectional, bool), f"{where}.bidirectional", "must be true or false")
        check(0.0 <= self.dropout < 1.0, f"{where}.dropout", f"must be in [0, 1), got {self.dropout!r}")
        self.diffusion.validate(f"{where}.diffusion")
        check(self.velocity_weight >= 0, f"{where}.velocity_weight", "must be >= 0")


class FaceDiffuserBaseline(nn.Module):
    kind = "facediffuser"
    stages = ("main",)

    def __init__(self, cfg: FaceDiffuserConfig | None = None):
        super().__init__()
        cfg = cfg or FaceDiffuserConfig()
        cfg.validate()
        self.cfg = cfg
        d = cfg.d_model
        self.audio_encoder = build_audio_encoder(cfg.audio)
        self.audio_proj = nn.Linear(cfg.audio.out_dim, d)
        self.motion_in = nn.Linear(NUM_CHANNELS, d)
        self.timestep = TimestepEmbedding(d)
        self.fuse = nn.Linear(3 * d, d)
        self.gru = nn.GRU(d, d, cfg.gru_layers, batch_first=True, bidirectional=cfg.bidirectional,
                          dropout=cfg.dropout if cfg.gru_layers > 1 else 0.0)
        self.head = nn.Linear(d * (2 if cfg.bidirectional else 1), NUM_CHANNELS)
        self.diffusion = RawDiffusion(cfg.diffusion)

    def trainable(self, stage: str = "main") -> nn.Module:
        if stage != "main":
            raise ValueError(f"{self.kind} has one training stage ('main'), not {stage!r}")
        return self

    def denoise(self, x_t: torch.Tensor, t: torch.Tensor, cond: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """x_t [B, L, 51] (diffusion space), t [B], audio [B, L, audio_dim] -> x0 estimate [B, L, 51]."""
        B, L, _ = x_t.shape
        step = self.timestep(t).expand(B, L, -1)
        h = F.gelu(self.fuse(torch.cat([self.motion_in(x_t), self.audio_proj(cond), step], dim=-1)))
        lengths = mask.sum(1).cpu()
        packed = pack_padded_sequence(h, lengths, batch_first=True, enforce_sorted=False)
        out, _ = self.gru(packed)
        out, _ = pad_packed_sequence(out, batch_first=True, total_length=L)
        return zero_padding(self.head(out), mask)

    def forward(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        target = batch["blendshapes"]
        check_motion(target, "batch['blendshapes']")
        cond, mask = audio_condition(self.audio_encoder, batch)
        x0 = zero_padding(to_diffusion_space(target), mask)
        t, x_t = self.diffusion.training_draw(x0, generator)
        x0_hat = self.denoise(zero_padding(x_t, mask), t, cond, mask)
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
            x0 = self.diffusion.sample(lambda x_t, t: self.denoise(zero_padding(x_t, mask), t, cond, mask),
                                       (B, L, NUM_CHANNELS), steps=steps, generator=generator,
                                       device=cond.device, dtype=cond.dtype)
            return zero_padding(from_diffusion_space(x0), mask), mask
        finally:
            self.train(was_training)
