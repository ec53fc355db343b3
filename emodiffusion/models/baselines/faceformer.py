"""FaceFormer-style deterministic regression: audio features -> transformer decoder -> 51 channels.

As in FaceFormer (Fan et al., CVPR 2022) the decoder is autoregressive by default: the query of
frame t is the embedding of the frame predicted at t - 1 (a learned start token for t = 0),
self-attention is causal with FaceFormer's periodic linear bias (ALiBi slopes per head, the
penalty growing by one step every ``period`` frames), and each frame cross-attends to the audio
embedding of the same frame only (the alignment mask). Training uses teacher forcing (the true
previous frames), inference feeds back its own predictions, one frame at a time.

``autoregressive = false`` gives the parallel variant: every query is the start token plus the
frame's audio embedding and position, self-attention is two-sided (the same periodic bias on |i - j|), and the whole
clip is predicted in one pass. Both build their masks for the clip's actual length: no 600-frame cap.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from emodiffusion.models.audio_encoder import build_audio_encoder
from emodiffusion.models.baselines.common import (NUM_CHANNELS, BaselineConfigMixin, audio_condition, check,
                                                  check_motion, check_positive_int, zero_padding)
from emodiffusion.models.losses import motion_loss
from emodiffusion.models.config import AudioEncoderConfig
from emodiffusion.models.layers import SinusoidalPositionalEncoding, sinusoidal_table


@dataclass
class FaceFormerConfig(BaselineConfigMixin):
    audio: AudioEncoderConfig = field(default_factory=AudioEncoderConfig)
    d_model: int = 128
    layers: int = 2
    heads: int = 4
    ff_dim: int = 256
    dropout: float = 0.0              # off by default: on the CPU it makes steps several times slower
    activation: str = "gelu"
    autoregressive: bool = True
    period: int = 25                 # frames per bias step (FaceFormer: 25 at 25 fps, 30 at 30 fps)
    velocity_weight: float = 0.0     # weight of the frame-difference MSE beside the MSE

    def validate(self, where: str = "faceformer") -> None:
        self.audio.validate(f"{where}.audio")
        for name in ("d_model", "layers", "heads", "ff_dim", "period"):
            check_positive_int(getattr(self, name), f"{where}.{name}")
        check(self.d_model % self.heads == 0, f"{where}.heads", f"must divide d_model={self.d_model}")
        check(0.0 <= self.dropout < 1.0, f"{where}.dropout", f"must be in [0, 1), got {self.dropout!r}")
        check(self.activation in ("gelu", "relu"), f"{where}.activation", f"must be 'gelu' or 'relu', got {self.activation!r}")
        check(isinstance(self.autoregressive, bool), f"{where}.autoregressive", "must be true or false")
        check(self.velocity_weight >= 0, f"{where}.velocity_weight", "must be >= 0")


def alibi_slopes(heads: int) -> torch.Tensor:
    """ALiBi's geometric head slopes 2^(-8 (h + 1) / heads)."""
    return torch.tensor([2.0 ** (-8.0 * (h + 1) / heads) for h in range(heads)])


def periodic_bias(length: int, heads: int, period: int, causal: bool, device=None) -> torch.Tensor:
    """[heads, L, L] additive attention bias: -slope_h * floor(distance / period); -inf on the future if causal."""
    pos = torch.arange(length, device=device)
    dist = pos[:, None] - pos[None, :]
    steps = torch.div(dist.abs(), period, rounding_mode="floor").float()
    bias = -alibi_slopes(heads).to(device)[:, None, None] * steps[None]
    if causal:
        bias = bias.masked_fill((dist < 0)[None], float("-inf"))
    return bias


def periodic_bias_row(t: int, heads: int, period: int, device=None) -> torch.Tensor:
    """Row t of the causal ``periodic_bias`` over keys 0..t: [heads, 1, t + 1]."""
    steps = torch.div(t - torch.arange(t + 1, device=device), period, rounding_mode="floor").float()
    return (-alibi_slopes(heads).to(device)[:, None] * steps[None]).unsqueeze(1)


def alignment_mask(length: int, device=None) -> torch.Tensor:
    """[L, L] cross-attention mask: frame t sees the audio of frame t only (0 there, -inf elsewhere)."""
    m = torch.full((length, length), float("-inf"), device=device)
    return m.fill_diagonal_(0.0)


class FaceFormerBaseline(nn.Module):
    kind = "faceformer"
    stages = ("main",)

    def __init__(self, cfg: FaceFormerConfig | None = None):
        super().__init__()
        cfg = cfg or FaceFormerConfig()
        cfg.validate()
        self.cfg = cfg
        d = cfg.d_model
        self.audio_encoder = build_audio_encoder(cfg.audio)
        self.audio_proj = nn.Linear(cfg.audio.out_dim, d)
        self.motion_in = nn.Linear(NUM_CHANNELS, d)
        self.start_token = nn.Parameter(torch.zeros(d))
        nn.init.normal_(self.start_token, std=0.02)
        self.pos = SinusoidalPositionalEncoding(d)
        self.layers = nn.ModuleList(
            nn.TransformerDecoderLayer(d, cfg.heads, cfg.ff_dim, cfg.dropout, cfg.activation,
                                       batch_first=True, norm_first=True) for _ in range(cfg.layers))
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, NUM_CHANNELS)

    def trainable(self, stage: str = "main") -> nn.Module:
        if stage != "main":
            raise ValueError(f"{self.kind} has one training stage ('main'), not {stage!r}")
        return self

    # -- the decoder --------------------------------------------------------------------------
    def _self_attention_mask(self, mask: torch.Tensor) -> torch.Tensor:
        """Periodic bias plus -inf on padded keys, as one float mask [B * heads, L, L]."""
        B, L = mask.shape
        bias = periodic_bias(L, self.cfg.heads, self.cfg.period, self.cfg.autoregressive, device=mask.device)
        padded = torch.zeros(B, L, device=mask.device).masked_fill(~mask, float("-inf"))
        full = bias[None] + padded[:, None, None, :]
        return full.reshape(B * self.cfg.heads, L, L)

    def _decode(self, queries: torch.Tensor, memory: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """queries, memory [B, L, d], mask [B, L] -> blendshapes [B, L, 51] (0 where padded).

        Padded memory frames are zeros and only their own (padded) frame attends to them, so no
        valid frame can see padding; each query row keeps at least one finite key (no NaNs).
        """
        L = queries.shape[1]
        self_mask = self._self_attention_mask(mask)
        cross_mask = alignment_mask(L, device=queries.device)
        h = self.pos(queries)
        for layer in self.layers:
            h = layer(h, memory, tgt_mask=self_mask, memory_mask=cross_mask)
        return zero_padding(self.head(self.norm(h)), mask)

    def _queries(self, memory: torch.Tensor, frames: torch.Tensor | None) -> torch.Tensor:
        """AR: the start token, then the previous frames' embeddings. Parallel: the start token
        plus the frame's audio, so the very first self-attention already mixes audio over time."""
        B = memory.shape[0]
        start = self.start_token.expand(B, 1, -1)
        if not self.cfg.autoregressive:
            return start + memory
        return torch.cat([start, self.motion_in(frames[:, :-1])], dim=1)

    def predict_frames(self, cond: torch.Tensor, mask: torch.Tensor, frames: torch.Tensor | None = None) -> torch.Tensor:
        """The parallel pass: with ``frames`` given (teacher forcing) or the parallel variant."""
        if self.cfg.autoregressive and frames is None:
            raise ValueError("the autoregressive decoder needs the previous frames (teacher forcing) here; "
                             "use generate() to roll it out")
        memory = zero_padding(self.audio_proj(cond), mask)
        return self._decode(self._queries(memory, frames), memory, mask)

    # -- training -----------------------------------------------------------------------------
    def forward(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        target = batch["blendshapes"]
        check_motion(target, "batch['blendshapes']")
        cond, mask = audio_condition(self.audio_encoder, batch)
        pred = self.predict_frames(cond, mask, target if self.cfg.autoregressive else None)
        return motion_loss(pred, target, mask, self.cfg.velocity_weight, "mse")

    # -- inference ----------------------------------------------------------------------------
    @torch.no_grad()
    def generate(self, audio: torch.Tensor, lengths: torch.Tensor | None = None, *, num_frames: int | None = None,
                 steps: int | None = None, generator: torch.Generator | None = None,
                 phones: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """audio [B, S] at 16 kHz -> (blendshapes [B, T, 51], valid-mask [B, T]); deterministic
        (``steps`` and ``generator`` are accepted for the common interface and unused)."""
        was_training = self.training
        self.eval()
        try:
            cond, mask = self.audio_encoder(audio, lengths, num_frames, phones=phones)  # phones: a phone front end's
            if not self.cfg.autoregressive:
                return self.predict_frames(cond, mask), mask
            return self._rollout(cond, mask), mask
        finally:
            self.train(was_training)

    def _rollout(self, cond: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Frame by frame, each prediction becoming the next query.

        Causal attention means earlier positions never change when a frame is appended, so each
        layer keeps its normalised inputs of the frames so far (a key/value cache) and only the
        new frame is computed: O(T) work per frame instead of re-running the whole prefix.
        Equal to the teacher-forced pass fed with the roll-out's own outputs (tested).
        """
        memory = zero_padding(self.audio_proj(cond), mask)
        B, L = mask.shape
        heads = self.cfg.heads
        padded = torch.zeros(B, L, device=mask.device, dtype=memory.dtype).masked_fill(~mask, float("-inf"))
        caches: list[torch.Tensor | None] = [None] * len(self.layers)
        query = self.start_token.expand(B, 1, -1)
        outputs = []
        for t in range(L):
            h = query + sinusoidal_table(torch.tensor([t], device=query.device), query.shape[-1]).to(query.dtype)
            row = periodic_bias_row(t, heads, self.cfg.period, device=mask.device).to(memory.dtype)
            attn_mask = (row[None] + padded[:, None, None, :t + 1]).reshape(B * heads, 1, t + 1)
            for i, layer in enumerate(self.layers):
                x = layer.norm1(h)
                caches[i] = x if caches[i] is None else torch.cat([caches[i], x], dim=1)
                h = h + layer.self_attn(x, caches[i], caches[i], attn_mask=attn_mask, need_weights=False)[0]
                mem = memory[:, t:t + 1]  # the alignment mask: frame t sees its own audio only
                h = h + layer.multihead_attn(layer.norm2(h), mem, mem, need_weights=False)[0]
                h = h + layer.linear2(layer.activation(layer.linear1(layer.norm3(h))))
            y = self.head(self.norm(h))
            outputs.append(y)
            query = self.motion_in(y)
        return zero_padding(torch.cat(outputs, dim=1), mask)
