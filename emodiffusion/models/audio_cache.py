"""Key/value caching for the concat denoiser whose audio tokens attend to audio only.

With ``denoiser.audio_attention = "audio_only"`` the audio tokens' states never depend on z or
t, so one pass of the audio through the skip stack (``audio_stream``) gives, at every layer, the
audio keys and values; each sampling step then runs only the prefix tokens (z, timestep,
emotion), which attend to themselves and to the cached audio (``prefix_through_stack``). The
uncached form is the whole sequence under ``audio_only_mask``; the two agree to float rounding
(tests/test_audio_cache.py). ``RegionPair`` steps both regions' denoisers as one batched pass
(their weights stacked on a region axis), which ``EmoDiffusion.generate`` runs for such a model.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from emodiffusion.models.layers import SkipTransformerEncoder, attend_and_feed, keys_values


def audio_only_mask(prefix: int, audio: int, device=None) -> torch.Tensor:
    """[L, L] attention mask, True = blocked: audio queries may not look at prefix keys."""
    L = prefix + audio
    blocked = torch.zeros(L, L, dtype=torch.bool, device=device)
    blocked[prefix:, :prefix] = True
    return blocked


def _check_layer(layer: nn.Module) -> None:
    if not (isinstance(layer, nn.TransformerEncoderLayer) and layer.norm_first and layer.self_attn.batch_first):
        raise TypeError("audio caching needs batch-first, norm-first nn.TransformerEncoderLayer blocks")


def audio_stream(stack: SkipTransformerEncoder, audio: torch.Tensor, mask: torch.Tensor | None) -> list:
    """Run the audio tokens [B, T, d] alone through the stack; per block, in execution order, the
    (keys, values) its prefix queries will attend to."""
    kpm = stack._key_padding(mask)  # as the uncached stack takes it (none while generating, if all valid)
    cache = []

    def step(layer, h):
        _check_layer(layer)
        cache.append(keys_values(layer, layer.norm1(h)))
        return layer(h, src_key_padding_mask=kpm)
    stack._run(audio, step)
    return cache


def _prefix_layer(layer: nn.TransformerEncoderLayer, x: torch.Tensor, k_a: torch.Tensor, v_a: torch.Tensor,
                  allowed: torch.Tensor | None) -> torch.Tensor:
    q, k_p, v_p = F.linear(layer.norm1(x), layer.self_attn.in_proj_weight, layer.self_attn.in_proj_bias).chunk(3, dim=-1)
    return attend_and_feed(layer, x, q, torch.cat([k_p, k_a], dim=1), torch.cat([v_p, v_a], dim=1), allowed)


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


# -- both regions in one pass ----------------------------------------------------------------------
@dataclass
class PairedAudio:
    """Both regions' cached audio: per block, (keys, values) [R, B, T, d]; the valid-mask [B, T]."""

    cache: list
    mask: torch.Tensor | None

    def twice(self) -> "PairedAudio":
        """The batch repeated (the conditional and unconditional halves of guidance)."""
        two = lambda t: torch.cat([t, t], dim=1)  # noqa: E731
        return PairedAudio([(two(k), two(v)) for k, v in self.cache],
                           None if self.mask is None else torch.cat([self.mask, self.mask]))


class RegionPair:
    """The regions' audio-only denoisers stepped as one batched pass: every weight of their prefix
    path stacked on a leading region axis, so each sampling step runs each operation once for all
    regions instead of once per region. The regions one at a time give the same outputs to float
    rounding (tests/test_audio_cache.py). z is [B, R, n, d] (batch first, as guidance splits it)."""

    def __init__(self, denoisers: list):
        if any(d.cfg.audio_attention != "audio_only" for d in denoisers):
            raise ValueError("RegionPair needs denoisers with audio_attention 'audio_only'")
        self.denoisers = denoisers
        stacks = [d.transformer for d in denoisers]
        self.params = {}
        for group in zip(*(s.blocks() for s in stacks)):
            for layer in group:
                _check_layer(layer)
            if len({layer.activation for layer in group}) != 1:
                raise ValueError("RegionPair needs the same activation in every region")
            a = [layer.self_attn for layer in group]
            self.params[id(group[0])] = {
                "norm1": _norms([layer.norm1 for layer in group]), "norm2": _norms([layer.norm2 for layer in group]),
                "qkv": _linears([x.in_proj_weight for x in a], [x.in_proj_bias for x in a]),
                "out": _linears([x.out_proj.weight for x in a], [x.out_proj.bias for x in a]),
                "ff1": _linears([layer.linear1.weight for layer in group], [layer.linear1.bias for layer in group]),
                "ff2": _linears([layer.linear2.weight for layer in group], [layer.linear2.bias for layer in group]),
                "activation": group[0].activation, "heads": a[0].num_heads}
        self.skips = [_linears([p.weight for p in ps], [p.bias for p in ps])
                      for ps in zip(*(s.skip_projections for s in stacks))]
        self.norm = _norms([s.norm for s in stacks])
        self.runner = stacks[0]  # its _run gives the block order; the steps below swap in the stacked weights

    def prepare(self, prepared: list) -> PairedAudio:
        """The regions' ``LatentDenoiser.prepare`` results (cached, same audio) stacked."""
        if any(p.cache is None for p in prepared):
            raise ValueError("RegionPair.prepare needs prepared audio with its cache (audio_only, cached=True)")
        cache = [(torch.stack([k for k, _ in kvs]), torch.stack([v for _, v in kvs])) for kvs in zip(*(p.cache for p in prepared))]
        return PairedAudio(cache, prepared[0].mask)

    def denoise(self, z_t: torch.Tensor, t: torch.Tensor, audio: PairedAudio, emotion: torch.Tensor | None = None,
                intensity: torch.Tensor | None = None) -> torch.Tensor:
        """The regions' model outputs [B, R, n, d] for z_t [B, R, n, d]."""
        prefix = torch.stack([d.prefix_tokens(z_t[:, r], t, emotion, intensity) for r, d in enumerate(self.denoisers)])
        R, B, P, d = prefix.shape
        allowed = None
        if audio.mask is not None:  # [R * B, 1, 1, P + T], True = attend
            allowed = torch.cat([audio.mask.new_ones(B, P), audio.mask], dim=1).repeat(R, 1)[:, None, None]
        layers = iter(audio.cache)

        def step(block, h):
            k_a, v_a = next(layers)
            return _paired_layer(self.params[id(block)], h, k_a, v_a, allowed, B, P)

        def project(i, h, skip):
            return _linear(self.skips[i], torch.cat([h, skip], dim=-1))
        h = self.runner._run(prefix.reshape(R, B * P, d), step, project, lambda h: _norm(self.norm, h))
        n = self.denoisers[0].latent_tokens
        h = h.view(R, B, P, d)[:, :, :n]
        return torch.stack([den.output_proj(h[r]) for r, den in enumerate(self.denoisers)], dim=1)


def _linears(weights, biases) -> tuple[torch.Tensor, torch.Tensor]:
    """Stacked for baddbmm: weights transposed [R, in, out], biases [R, 1, out]."""
    return torch.stack([w.t() for w in weights]), torch.stack(biases)[:, None]


def _linear(wb, x: torch.Tensor) -> torch.Tensor:
    return torch.baddbmm(wb[1], x, wb[0])


def _norms(norms) -> tuple:
    return torch.stack([m.weight for m in norms])[:, None], torch.stack([m.bias for m in norms])[:, None], norms[0].eps


def _norm(wbe, x: torch.Tensor) -> torch.Tensor:
    w, b, eps = wbe
    return torch.addcmul(b, F.layer_norm(x, x.shape[-1:], eps=eps), w)


def _paired_layer(p: dict, x: torch.Tensor, k_a: torch.Tensor, v_a: torch.Tensor, allowed, B: int, P: int) -> torch.Tensor:
    """One norm-first encoder block for x [R, B * P, d], its queries attending to themselves and
    to the cached audio k_a, v_a [R, B, T, d]: ``_prefix_layer`` for all regions at once."""
    R, _, d = x.shape
    heads = p["heads"]
    q, k_p, v_p = _linear(p["qkv"], _norm(p["norm1"], x)).chunk(3, dim=-1)
    k = torch.cat([k_p.reshape(R, B, P, d), k_a], dim=2)
    v = torch.cat([v_p.reshape(R, B, P, d), v_a], dim=2)
    split = lambda t: t.reshape(R * B, -1, heads, d // heads).transpose(1, 2)  # noqa: E731
    a = F.scaled_dot_product_attention(split(q), split(k), split(v), attn_mask=allowed)
    x = x + _linear(p["out"], a.transpose(1, 2).reshape(R, B * P, d))
    return x + _linear(p["ff2"], p["activation"](_linear(p["ff1"], _norm(p["norm2"], x))))
