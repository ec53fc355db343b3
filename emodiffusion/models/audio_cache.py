"""Key/value caching for the concat denoiser whose audio tokens attend to audio only.

With ``denoiser.audio_attention = "audio_only"`` the audio tokens' states never depend on z or
t, so one pass of the audio through the skip stack (``audio_stream``) gives, at every layer, the
audio keys and values; each sampling step then runs only the prefix tokens (z, timestep,
emotion), which attend to themselves and to the cached audio (``prefix_through_stack``). The
uncached form is the whole sequence under ``audio_only_mask``; the two agree to float rounding
(tests/test_audio_cache.py).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from emodiffusion.models.layers import SkipTransformerEncoder


def audio_only_mask(prefix: int, audio: int, device=None) -> torch.Tensor:
    """[L, L] attention mask, True = blocked: audio queries may not look at prefix keys."""
    L = prefix + audio
    blocked = torch.zeros(L, L, dtype=torch.bool, device=device)
    blocked[prefix:, :prefix] = True
    return blocked


def _check_layer(layer: nn.Module) -> None:
    if not (isinstance(layer, nn.TransformerEncoderLayer) and layer.norm_first and layer.self_attn.batch_first):
        raise TypeError("audio caching needs batch-first, norm-first nn.TransformerEncoderLayer blocks")


def _kv(layer: nn.TransformerEncoderLayer, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    d = h.shape[-1]
    w, b = layer.self_attn.in_proj_weight, layer.self_attn.in_proj_bias
    hn = layer.norm1(h)
    return F.linear(hn, w[d:2 * d], b[d:2 * d]), F.linear(hn, w[2 * d:], b[2 * d:])


def audio_stream(stack: SkipTransformerEncoder, audio: torch.Tensor, mask: torch.Tensor | None) -> list:
    """Run the audio tokens [B, T, d] alone through the stack; per block, in execution order, the
    (keys, values) its prefix queries will attend to."""
    kpm = stack._key_padding(mask)  # as the uncached stack takes it (none while generating, if all valid)
    cache = []

    def step(layer, h):
        _check_layer(layer)
        cache.append(_kv(layer, h))
        return layer(h, src_key_padding_mask=kpm)
    stack._run(audio, step)
    return cache


def _prefix_layer(layer: nn.TransformerEncoderLayer, x: torch.Tensor, k_a: torch.Tensor, v_a: torch.Tensor,
                  allowed: torch.Tensor | None) -> torch.Tensor:
    attn = layer.self_attn
    B, P, d = x.shape
    heads = attn.num_heads
    q, k_p, v_p = F.linear(layer.norm1(x), attn.in_proj_weight, attn.in_proj_bias).chunk(3, dim=-1)
    k, v = torch.cat([k_p, k_a], dim=1), torch.cat([v_p, v_a], dim=1)
    split = lambda t: t.view(B, t.shape[1], heads, d // heads).transpose(1, 2)
    a = F.scaled_dot_product_attention(split(q), split(k), split(v), attn_mask=allowed)
    x = x + attn.out_proj(a.transpose(1, 2).reshape(B, P, d))
    return x + layer.linear2(layer.activation(layer.linear1(layer.norm2(x))))


def prefix_through_stack(stack: SkipTransformerEncoder, prefix: torch.Tensor, cache: list,
                         audio_mask: torch.Tensor | None) -> torch.Tensor:
    """The prefix tokens [B, P, d] through the stack, attending to themselves and the cached audio."""
    allowed = None
    if audio_mask is not None:  # [B, 1, 1, P + T], True = attend
        allowed = torch.cat([audio_mask.new_ones(prefix.shape[0], prefix.shape[1]), audio_mask], dim=1)[:, None, None]
    layers = iter(cache)

    def step(layer, h):
        k_a, v_a = next(layers)
        return _prefix_layer(layer, h, k_a, v_a, allowed)
    return stack._run(prefix, step)
