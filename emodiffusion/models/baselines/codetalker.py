"""CodeTalker-style discrete motion prior: a VQ-VAE over motion, then audio -> codes.

As in CodeTalker (Xing et al., CVPR 2023), training has two stages:

1. ``vq``: a VQ-VAE learns a codebook of facial motion. Each frame's latent (width d) is split into
   ``parts`` tokens of width d / parts (CodeTalker's "face components"), each replaced by its
   nearest entry of one shared codebook; the decoder maps the quantised sequence back to the 51
   channels. Loss: reconstruction MSE + codebook loss + beta * commitment loss, straight-through.
   The codebook starts from real latents and unused codes are restarted (see _maintain_codebook).
2. ``predictor``: with the VQ-VAE frozen, an audio model predicts each frame's codes. CodeTalker
   regresses features autoregressively; this baseline classifies the codes in one parallel pass
   (cross-entropy against the codes the frozen encoder gives the ground truth), plus the two
   regression terms CodeTalker trains with: the expected code embedding against the true
   quantised feature, and that expectation decoded by the frozen decoder against the motion.

Inference takes each token's most likely code and decodes it with the frozen decoder, so the
output is deterministic and always a combination of learned motion "atoms".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from emodiffusion.models.audio_encoder import build_audio_encoder
from emodiffusion.models.baselines.common import (NUM_CHANNELS, BaselineConfigMixin, MaskedConvBlock,
                                                  audio_condition, check, check_motion, check_positive_int,
                                                  plain_transformer, zero_padding)
from emodiffusion.models.losses import masked_mse, masked_velocity_mse
from emodiffusion.models.config import AudioEncoderConfig
from emodiffusion.models.layers import SinusoidalPositionalEncoding

STAGES = ("vq", "predictor")


@dataclass
class CodeTalkerConfig(BaselineConfigMixin):
    audio: AudioEncoderConfig = field(default_factory=AudioEncoderConfig)
    d_model: int = 128               # the VQ latent width per frame (= parts * code width)
    parts: int = 8                   # CodeTalker's face_quan_num
    codebook_size: int = 256
    vq_layers: int = 2               # transformer layers in the VQ encoder and in its decoder
    predictor_layers: int = 3
    heads: int = 4
    ff_dim: int = 256
    dropout: float = 0.0              # off by default: on the CPU it makes steps several times slower
    conv_kernel: int = 5
    commitment: float = 0.25         # beta of the VQ-VAE commitment loss
    restart_dead_codes: bool = True  # stage 1: codes unused for ~30 steps jump to a current latent
    velocity_weight: float = 0.0     # stage 1 reconstruction: frame-difference MSE
    feature_weight: float = 1.0      # stage 2: expected code embedding vs the true quantised feature
    motion_weight: float = 1.0       # stage 2: that expectation decoded vs the motion

    def validate(self, where: str = "codetalker") -> None:
        self.audio.validate(f"{where}.audio")
        for name in ("d_model", "parts", "codebook_size", "vq_layers", "predictor_layers", "heads", "ff_dim"):
            check_positive_int(getattr(self, name), f"{where}.{name}")
        check(self.d_model % self.parts == 0, f"{where}.parts", f"must divide d_model={self.d_model}")
        check(self.d_model % self.heads == 0, f"{where}.heads", f"must divide d_model={self.d_model}")
        check(0.0 <= self.dropout < 1.0, f"{where}.dropout", f"must be in [0, 1), got {self.dropout!r}")
        check(isinstance(self.conv_kernel, int) and self.conv_kernel % 2 == 1, f"{where}.conv_kernel",
              f"must be an odd int, got {self.conv_kernel!r}")
        check(isinstance(self.restart_dead_codes, bool), f"{where}.restart_dead_codes", "must be true or false")
        for name in ("commitment", "velocity_weight", "feature_weight", "motion_weight"):
            check(getattr(self, name) >= 0, f"{where}.{name}", "must be >= 0")


class MotionVQVAE(nn.Module):
    """Stage 1: motion [B, L, 51] -> codes [B, L, parts] -> motion."""

    def __init__(self, cfg: CodeTalkerConfig):
        super().__init__()
        d = cfg.d_model
        self.parts, self.code_dim = cfg.parts, d // cfg.parts
        self.enc_in = nn.Linear(NUM_CHANNELS, d)
        self.enc_conv = MaskedConvBlock(d, cfg.conv_kernel)
        self.enc_transformer = plain_transformer(d, cfg.vq_layers, cfg.heads, cfg.ff_dim, cfg.dropout, "gelu")
        self.codebook = nn.Embedding(cfg.codebook_size, self.code_dim)
        nn.init.uniform_(self.codebook.weight, -1.0 / cfg.codebook_size, 1.0 / cfg.codebook_size)
        self.dec_transformer = plain_transformer(d, cfg.vq_layers, cfg.heads, cfg.ff_dim, cfg.dropout, "gelu")
        self.dec_conv = MaskedConvBlock(d, cfg.conv_kernel)
        self.dec_out = nn.Linear(d, NUM_CHANNELS)
        self.pos = SinusoidalPositionalEncoding(d)
        self.restart_dead_codes = cfg.restart_dead_codes
        # Codebook upkeep (buffers, so they are checkpointed): whether the codebook has been set
        # from real latents yet, and each code's moving-average share of the tokens.
        self.register_buffer("initialized", torch.zeros((), dtype=torch.bool))
        self.register_buffer("usage", torch.full((cfg.codebook_size,), 1.0 / cfg.codebook_size))

    @torch.no_grad()
    def _maintain_codebook(self, tokens: torch.Tensor, generator: torch.Generator | None) -> None:
        """Without this a small VQ-VAE collapses onto a handful of codes (seen: 8 of 256 used).

        On the first training step the codebook is set to random latents of the batch; later,
        codes whose usage share fell below 1/32 of uniform are moved onto random current latents.
        """
        K = self.codebook.num_embeddings
        weight = self.codebook.weight.data
        if not bool(self.initialized):
            pick = torch.randint(0, tokens.shape[0], (K,), generator=generator, device=tokens.device)
            weight.copy_(tokens[pick])
            self.initialized.fill_(True)
            return
        if self.restart_dead_codes:
            dead = torch.nonzero(self.usage < 1.0 / (32 * K)).flatten()
            if dead.numel():
                pick = torch.randint(0, tokens.shape[0], (dead.numel(),), generator=generator, device=tokens.device)
                weight[dead] = tokens[pick]
                self.usage[dead] = 1.0 / K

    def encode(self, motion: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """The continuous latent z_e [B, L, parts, code_dim]."""
        h = self.enc_conv(self.enc_in(motion), mask)
        h = self.enc_transformer(self.pos(h), src_key_padding_mask=~mask)
        return zero_padding(h, mask).unflatten(-1, (self.parts, self.code_dim))

    def nearest_codes(self, z: torch.Tensor) -> torch.Tensor:
        """Index of the nearest codebook entry for each token: [..., code_dim] -> [...]."""
        flat = z.reshape(-1, self.code_dim)
        dist = (flat.pow(2).sum(1, keepdim=True) - 2 * flat @ self.codebook.weight.t()
                + self.codebook.weight.pow(2).sum(1)[None])
        return dist.argmin(1).view(z.shape[:-1])

    def decode_embeddings(self, z_q: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Quantised (or expected) embeddings [B, L, parts, code_dim] -> motion [B, L, 51]."""
        h = z_q.flatten(-2)
        h = self.dec_transformer(self.pos(zero_padding(h, mask)), src_key_padding_mask=~mask)
        return zero_padding(self.dec_out(self.dec_conv(h, mask)), mask)

    def decode_codes(self, codes: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.decode_embeddings(self.codebook(codes), mask)

    def loss(self, motion: torch.Tensor, mask: torch.Tensor, velocity_weight: float, commitment: float,
             generator: torch.Generator | None = None) -> dict:
        z_e = self.encode(motion, mask)
        token_mask = mask[:, :, None].expand(-1, -1, self.parts)
        if self.training:  # before the codebook enters this step's graph
            self._maintain_codebook(z_e.detach()[token_mask], generator)
        codes = self.nearest_codes(z_e)
        z_q = self.codebook(codes)
        codebook_loss = masked_mse(z_q, z_e.detach(), token_mask)
        commit_loss = masked_mse(z_e, z_q.detach(), token_mask)
        recon = self.decode_embeddings(z_e + (z_q - z_e).detach(), mask)  # straight-through gradient
        out = {"recon": masked_mse(recon, motion, mask), "codebook": codebook_loss, "commitment": commit_loss}
        total = out["recon"] + codebook_loss + commitment * commit_loss
        if velocity_weight > 0:
            out["velocity"] = masked_velocity_mse(recon, motion, mask)
            total = total + velocity_weight * out["velocity"]
        used = codes[mask]
        probs = torch.bincount(used.flatten(), minlength=self.codebook.num_embeddings).float()
        probs = probs / probs.sum().clamp_min(1.0)
        if self.training:
            self.usage.mul_(0.9).add_(probs, alpha=0.1)
        out["perplexity"] = torch.exp(-(probs * torch.log(probs.clamp_min(1e-10))).sum()).detach()
        out["total"] = total
        return out


class CodeTalkerBaseline(nn.Module):
    kind = "codetalker"
    stages = STAGES

    def __init__(self, cfg: CodeTalkerConfig | None = None):
        super().__init__()
        cfg = cfg or CodeTalkerConfig()
        cfg.validate()
        self.cfg = cfg
        d = cfg.d_model
        self.vq = MotionVQVAE(cfg)
        self.audio_encoder = build_audio_encoder(cfg.audio)
        self.audio_proj = nn.Linear(cfg.audio.out_dim, d)
        self.pos = SinusoidalPositionalEncoding(d)
        self.code_predictor = plain_transformer(d, cfg.predictor_layers, cfg.heads, cfg.ff_dim, cfg.dropout, "gelu")
        self.code_head = nn.Linear(d, cfg.parts * cfg.codebook_size)
        self.stage = "vq"

    def set_stage(self, stage: str) -> "CodeTalkerBaseline":
        """'vq' trains the VQ-VAE; 'predictor' freezes it and trains the audio -> code model."""
        if stage not in STAGES:
            raise ValueError(f"codetalker stage must be one of {', '.join(STAGES)}, not {stage!r}")
        self.stage = stage
        for p in self.vq.parameters():
            p.requires_grad_(stage == "vq")
        return self.train(self.training)

    def trainable(self, stage: str) -> nn.Module:
        """The parameters the given stage optimises (and that its EMA averages)."""
        self.set_stage(stage)
        if stage == "vq":
            return self.vq
        return nn.ModuleDict({"audio_encoder": self.audio_encoder, "audio_proj": self.audio_proj,
                              "code_predictor": self.code_predictor, "code_head": self.code_head})

    def train(self, mode: bool = True):
        super().train(mode)
        if getattr(self, "stage", "vq") == "predictor":
            self.vq.eval()  # frozen in stage 2: no dropout
        return self

    def code_logits(self, cond: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Audio [B, L, audio_dim] -> logits [B, L, parts, codebook_size]."""
        h = self.pos(zero_padding(self.audio_proj(cond), mask))
        h = self.code_predictor(h, src_key_padding_mask=~mask)
        return self.code_head(h).unflatten(-1, (self.cfg.parts, self.cfg.codebook_size))

    def forward(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        target = batch["blendshapes"]
        check_motion(target, "batch['blendshapes']")
        mask = batch["mask"]
        if self.stage == "vq":
            out = self.vq.loss(target, mask, self.cfg.velocity_weight, self.cfg.commitment, generator)
            out["loss"] = out["total"]
            return out
        cond, mask = audio_condition(self.audio_encoder, batch)
        with torch.no_grad():
            z_e = self.vq.encode(target, mask)
            codes = self.vq.nearest_codes(z_e)
            z_q = self.vq.codebook(codes)
        logits = self.code_logits(cond, mask)
        token_mask = mask[:, :, None].expand(-1, -1, self.cfg.parts)
        ce = F.cross_entropy(logits[token_mask], codes[token_mask])
        expected = logits.softmax(-1) @ self.vq.codebook.weight  # [B, L, parts, code_dim]
        out = {"code_ce": ce,
               "code_accuracy": (logits.argmax(-1) == codes)[token_mask].float().mean().detach(),
               "feature": masked_mse(expected, z_q, token_mask)}
        total = ce + self.cfg.feature_weight * out["feature"]
        if self.cfg.motion_weight > 0:
            out["motion"] = masked_mse(self.vq.decode_embeddings(expected, mask), target, mask)
            total = total + self.cfg.motion_weight * out["motion"]
        out["total"] = out["loss"] = total
        return out

    @torch.no_grad()
    def reconstruct(self, motion: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Stage 1's round trip motion -> codes -> motion (how much the codebook can express)."""
        return self.vq.decode_codes(self.vq.nearest_codes(self.vq.encode(motion, mask)), mask)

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
            codes = self.code_logits(cond, mask).argmax(-1)
            return self.vq.decode_codes(codes, mask), mask
        finally:
            self.train(was_training)

