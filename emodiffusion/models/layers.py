"""Building blocks shared by the VAE, the denoiser, the adapter and the audio encoder.

Masks follow the dataset's convention: ``mask`` is True at VALID positions. PyTorch's attention
wants the opposite (True = ignore), so the stacks convert once, here.
"""

from __future__ import annotations

import contextlib
import contextvars
import math

import torch
import torch.nn.functional as F
from torch import nn

from emodiffusion.models.config import MEL_NORMS, TransformerConfig


def sinusoidal_table(positions: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal embedding of (possibly fractional) ``positions`` [...] -> [..., dim].

    Computed on the fly from the positions, so there is no length cap (unlike a learned table).
    """
    half = dim // 2
    freq = torch.exp(-math.log(10000.0) * torch.arange(half, device=positions.device, dtype=torch.float32) / max(half, 1))
    angles = positions.to(torch.float32).unsqueeze(-1) * freq
    emb = torch.cat([torch.sin(angles), torch.cos(angles)], dim=-1)
    if dim % 2:
        emb = torch.cat([emb, torch.zeros_like(emb[..., :1])], dim=-1)
    return emb


class SinusoidalPositionalEncoding(nn.Module):
    """Adds the sinusoidal encoding of positions ``offset .. offset + L`` to x [B, L, d]."""

    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim
        self._tables: dict = {}  # (offset, length, device) -> its sinusoids; not a buffer, so never saved

    def forward(self, x: torch.Tensor, offset: int = 0) -> torch.Tensor:
        # a generating call adds the same few tables every step (a tenth of a millisecond each); the
        # cached table is the one computed for that key, so training and generation see the same values
        key = (offset, x.shape[1], x.device)
        table = self._tables.get(key)
        if table is None:
            if len(self._tables) >= 64:  # lengths vary with the audio: keep the cache small
                self._tables.clear()
            table = sinusoidal_table(torch.arange(offset, offset + x.shape[1], device=x.device), self.dim)
            if not torch.is_inference_mode_enabled():  # an inference tensor cannot enter autograd later
                self._tables[key] = table
        return x + table.to(x.dtype)


class TimestepEmbedding(nn.Module):
    """Diffusion step t [B] -> one token [B, 1, d] (sinusoid then a small MLP)."""

    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim
        self.mlp = nn.Sequential(nn.Linear(dim, dim), nn.SiLU(), nn.Linear(dim, dim))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        return self.mlp(sinusoidal_table(t.float(), self.dim)).unsqueeze(1)


def padding_mask(mask: torch.Tensor | None) -> torch.Tensor | None:
    """Valid-mask (True = frame) -> key padding mask (True = ignore), checking no row is empty."""
    if mask is None:
        return None
    if mask.dtype != torch.bool:
        raise TypeError(f"mask must be a bool tensor (True = valid frame), got {mask.dtype}")
    if not bool(mask.any(dim=1).all()):
        raise ValueError("mask: every sequence needs at least one valid position")
    return ~mask


def lengths_to_mask(lengths: torch.Tensor, max_len: int | None = None) -> torch.Tensor:
    """Lengths [B] -> valid-mask [B, max_len] (True = frame)."""
    max_len = int(lengths.max()) if max_len is None else max_len
    return torch.arange(max_len, device=lengths.device).unsqueeze(0) < lengths.unsqueeze(1)


MEL_STD_FLOOR = 0.1  # normalize_window's window_mean_std: a band that barely moves (silence) is not blown up


def normalize_window(feats: torch.Tensor, mask: torch.Tensor, sub_frames: int, mode: str) -> torch.Tensor:
    """The mel encoder's ``model.audio.mel_norm``: stacked log-mel [B, T, sub * M] with each band's
    mean over the window's valid frames removed (``window_mean``; ``window_mean_std`` also divides
    by its spread); padded frames stay zero and never enter the statistics."""
    if mode == "fixed":
        return feats
    if mode not in MEL_NORMS:
        raise ValueError(f"normalize_window: mode must be one of {', '.join(MEL_NORMS)}, got {mode!r}")
    B, T, D = feats.shape
    x = feats.reshape(B, T * sub_frames, D // sub_frames)
    m = mask.repeat_interleave(sub_frames, dim=1).unsqueeze(-1).to(x.dtype)
    count = m.sum(dim=1, keepdim=True).clamp_min(1.0)
    x = (x - (x * m).sum(dim=1, keepdim=True) / count) * m
    if mode == "window_mean_std":
        x = x / (((x * x).sum(dim=1, keepdim=True) / count).sqrt() + MEL_STD_FLOOR)
    return x.reshape(B, T, D)


_GENERATING = contextvars.ContextVar("generating", default=False)


@contextlib.contextmanager
def inference_kernels():
    """Within it (EmoDiffusion.generate), the skip transformers in eval mode pass no all-valid
    padding mask, and an encoder asked for its first rows only (``keep``) computes only those in
    its last block. Training, validation and resume never run inside it, so they keep every op."""
    token = _GENERATING.set(True)
    try:
        yield
    finally:
        _GENERATING.reset(token)


def attend_and_feed(layer: nn.TransformerEncoderLayer, x: torch.Tensor, q: torch.Tensor, k: torch.Tensor,
                    v: torch.Tensor, allowed: torch.Tensor | None) -> torch.Tensor:
    """The rest of a norm-first encoder block for rows x [B, P, d] whose queries q [B, P, d] attend
    to keys and values k, v [B, L, d] (``allowed``: True = attend, broadcast to [B, heads, P, L]):
    attention, output projection and residual, then the feed-forward half."""
    attn = layer.self_attn
    B, P, d = x.shape
    split = lambda t: t.reshape(B, t.shape[1], attn.num_heads, d // attn.num_heads).transpose(1, 2)  # noqa: E731
    a = F.scaled_dot_product_attention(split(q), split(k), split(v), attn_mask=allowed)
    y = x + attn.out_proj(a.transpose(1, 2).reshape(B, P, d))
    return y + layer.linear2(layer.activation(layer.linear1(layer.norm2(y))))


def keys_values(layer: nn.TransformerEncoderLayer, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A block's keys and values [B, L, d] of rows ``h`` already through its first norm."""
    d = h.shape[-1]
    w, b = layer.self_attn.in_proj_weight, layer.self_attn.in_proj_bias
    return F.linear(h, w[d:], b[d:]).chunk(2, dim=-1)


def _first_rows(layer: nn.TransformerEncoderLayer, x: torch.Tensor, keep: int, attn_mask: torch.Tensor | None,
                key_padding: torch.Tensor | None) -> torch.Tensor:
    """A norm-first encoder block's output for the first ``keep`` rows of x [B, L, d] only: their
    queries attend to every row's keys and values, as in the whole block; the other rows' outputs,
    which nobody reads after the last block, are never computed (their attention, projection and
    feed-forward)."""
    d = x.shape[-1]
    h = layer.norm1(x)
    w, b = layer.self_attn.in_proj_weight, layer.self_attn.in_proj_bias
    k, v = keys_values(layer, h)
    allowed = None
    if key_padding is not None:
        allowed = ~key_padding[:, None, None, :]
    if attn_mask is not None:
        rows = ~attn_mask[:keep][None, None]
        allowed = rows if allowed is None else allowed & rows
    return attend_and_feed(layer, x[:, :keep], F.linear(h[:, :keep], w[:d], b[:d]), k, v, allowed)


def _split_layers(n: int) -> tuple[int, int]:
    """(in/out block count, middle block count): odd n -> (n-1)/2, 1; even n -> n/2, 0."""
    return n // 2, n % 2


class _SkipStack(nn.Module):
    """U-Net-style long skips: in blocks, a middle block, out blocks that each concatenate the
    matching in activation (last in <-> first out) and project 2d -> d before their layer."""

    def __init__(self, make_layer, d_model: int, num_layers: int):
        super().__init__()
        n_side, n_mid = _split_layers(num_layers)
        self.input_blocks = nn.ModuleList(make_layer() for _ in range(n_side))
        self.middle_block = make_layer() if n_mid else None
        self.output_blocks = nn.ModuleList(make_layer() for _ in range(n_side))
        self.skip_projections = nn.ModuleList(nn.Linear(2 * d_model, d_model) for _ in range(n_side))
        self.norm = nn.LayerNorm(d_model)

    def _key_padding(self, mask: torch.Tensor | None) -> torch.Tensor | None:
        """The key padding mask for ``mask``; None where nothing is padded while generating
        (``inference_kernels``, eval mode): PyTorch's fused inference kernels run faster without
        one (docs/inference.md, "Where a sampling step goes"). Training, validation and the frozen
        modules inside a training step keep every mask, so runs and their exact resume are as before."""
        kpm = padding_mask(mask)
        if kpm is not None and _GENERATING.get() and not self.training and not bool(kpm.any()):
            return None
        return kpm

    def _run(self, x: torch.Tensor, step, project=None, finish=None, last=None) -> torch.Tensor:
        """``step(block, x)`` through the blocks in order (``last(block, x)`` for the final one,
        if given); ``project(i, x, skip)`` and ``finish(x)`` replace the skip projections and the
        final norm (audio_cache.RegionPair runs stacked ones)."""
        project = project or (lambda i, h, skip: self.skip_projections[i](torch.cat([h, skip], dim=-1)))
        final = self.blocks()[-1] if last is not None else None  # no list built on the usual path
        run = lambda block, h: (last if block is final else step)(block, h)  # noqa: E731
        skips = []
        for block in self.input_blocks:
            x = run(block, x)
            skips.append(x)
        if self.middle_block is not None:
            x = run(self.middle_block, x)
        for i, block in enumerate(self.output_blocks):
            x = run(block, project(i, x, skips.pop()))
        return (finish or self.norm)(x)

    def blocks(self) -> list[nn.Module]:
        """The transformer blocks in the order ``_run`` steps through them."""
        return [*self.input_blocks, *([self.middle_block] if self.middle_block is not None else []), *self.output_blocks]


class SkipTransformerEncoder(_SkipStack):
    """Self-attention stack with long skips. x [B, L, d], mask [B, L] (True = valid)."""

    def __init__(self, d_model: int, cfg: TransformerConfig):
        def make():
            return nn.TransformerEncoderLayer(d_model, cfg.heads, cfg.ff_dim, cfg.dropout, cfg.activation,
                                              batch_first=True, norm_first=True)
        super().__init__(make, d_model, cfg.layers)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None,
                attn_mask: torch.Tensor | None = None, keep: int | None = None) -> torch.Tensor:
        """``attn_mask`` [L, L] (True = blocked), e.g. audio_cache.audio_only_mask. ``keep``: only
        the first ``keep`` output rows are wanted; while generating (``inference_kernels``, eval
        mode, and a bool [L, L] attn_mask or none) the last block computes only those, and the
        result is [B, keep, d]; else [B, L, d]."""
        kpm = self._key_padding(mask)
        last = None
        plain_mask = attn_mask is None or (attn_mask.dtype == torch.bool and attn_mask.ndim == 2)
        if keep is not None and plain_mask and _GENERATING.get() and not self.training:
            last = lambda layer, h: _first_rows(layer, h, keep, attn_mask, kpm)  # noqa: E731
        return self._run(x, lambda layer, h: layer(h, src_mask=attn_mask, src_key_padding_mask=kpm), last=last)


class SkipTransformerDecoder(_SkipStack):
    """Self-attention over queries plus cross-attention to a memory, with long skips.

    queries [B, L, d] with ``mask`` [B, L]; memory [B, M, d] with ``memory_mask`` [B, M].
    """

    def __init__(self, d_model: int, cfg: TransformerConfig):
        def make():
            return nn.TransformerDecoderLayer(d_model, cfg.heads, cfg.ff_dim, cfg.dropout, cfg.activation,
                                              batch_first=True, norm_first=True)
        super().__init__(make, d_model, cfg.layers)

    def forward(self, queries: torch.Tensor, memory: torch.Tensor, mask: torch.Tensor | None = None,
                memory_mask: torch.Tensor | None = None) -> torch.Tensor:
        kpm, mkpm = self._key_padding(mask), self._key_padding(memory_mask)
        return self._run(queries, lambda layer, h: layer(h, memory, tgt_key_padding_mask=kpm,
                                                         memory_key_padding_mask=mkpm))


def freeze(module: nn.Module) -> nn.Module:
    """No parameter of ``module`` gets gradients, and it runs in eval mode (no dropout)."""
    for p in module.parameters():
        p.requires_grad_(False)
    return module.eval()
