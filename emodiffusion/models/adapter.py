"""F_apt, the Emotion Adapter: an emotion classifier of upper-face motion.

The classifier is a skip transformer encoder (4 layers, 4 heads in the paper) over
[class token, frames]; the class token's output gives the logits of the nine emotions. Its
training loss and L_upper (eq. 6), which uses it frozen, are in ``models.losses``.
"""

from __future__ import annotations

import torch
from torch import nn

from emodiffusion.models.config import AdapterConfig
from emodiffusion.models.layers import SinusoidalPositionalEncoding, SkipTransformerEncoder
from emodiffusion.models.losses import labelled_cross_entropy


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
