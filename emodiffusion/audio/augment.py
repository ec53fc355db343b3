"""Training-time audio augmentation, per clip, with all randomness from one torch.Generator.

Each effect is applied with its own probability: additive noise at a random SNR, reverberation
with a synthetic exponentially decaying impulse response, gain, spectral tilt, and speed
perturbation. Speed perturbation changes the clip's duration, so it also time-stretches the
blendshapes to keep mouth and sound in sync (``augment_clip`` returns both).
The result is scaled down (never clipped) if its peak would exceed 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from emodiffusion.jsonconfig import ConfigError
from emodiffusion.timing import SAMPLE_RATE, SAMPLES_PER_FRAME


@dataclass
class AugmentConfig:
    enabled: bool = False
    noise_prob: float = 0.5
    snr_db: list = field(default_factory=lambda: [5.0, 30.0])
    reverb_prob: float = 0.3
    rt60_s: list = field(default_factory=lambda: [0.15, 0.7])
    reverb_wet: list = field(default_factory=lambda: [0.2, 0.6])
    gain_prob: float = 0.5
    gain_db: list = field(default_factory=lambda: [-10.0, 6.0])
    tilt_prob: float = 0.3
    tilt: list = field(default_factory=lambda: [-0.6, 0.6])          # first-order filter coefficient: > 0 brighter, < 0 darker
    speed_prob: float = 0.3
    speed: list = field(default_factory=lambda: [0.9, 1.1])

    def validate(self, where: str = "augment") -> None:
        for name in ("noise_prob", "reverb_prob", "gain_prob", "tilt_prob", "speed_prob"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"{where}.{name}: must be a probability in [0, 1], got {v!r}")
        for name in ("snr_db", "rt60_s", "reverb_wet", "gain_db", "tilt", "speed"):
            v = getattr(self, name)
            if not (isinstance(v, (list, tuple)) and len(v) == 2 and v[0] <= v[1]):
                raise ConfigError(f"{where}.{name}: must be a [low, high] pair with low <= high, got {v!r}")
        if self.speed[0] <= 0 or self.rt60_s[0] <= 0:
            raise ConfigError(f"{where}: speed and rt60_s must be > 0")
        if not (-1 < self.tilt[0] and self.tilt[1] < 1):
            raise ConfigError(f"{where}.tilt: coefficients must lie in (-1, 1)")


def _uniform(g: torch.Generator, lo: float, hi: float) -> float:
    return lo + (hi - lo) * float(torch.rand((), generator=g))


def _chance(g: torch.Generator, p: float) -> bool:
    return p > 0 and float(torch.rand((), generator=g)) < p


def add_noise(audio: torch.Tensor, snr_db: float, g: torch.Generator) -> torch.Tensor:
    noise = torch.randn(audio.shape, generator=g, dtype=audio.dtype)
    signal_power = audio.pow(2).mean().clamp_min(1e-10)
    scale = torch.sqrt(signal_power / (noise.pow(2).mean() * 10 ** (snr_db / 10)))
    return audio + scale * noise


def synthetic_impulse_response(rt60: float, sample_rate: int, g: torch.Generator) -> torch.Tensor:
    """Gaussian noise under an exponential envelope that falls 60 dB in ``rt60`` seconds."""
    n = max(2, int(rt60 * sample_rate))
    t = torch.arange(n, dtype=torch.float32) / sample_rate
    ir = torch.randn(n, generator=g) * torch.exp(-6.9078 * t / rt60)  # ln(1000) = 6.9078
    ir[0] = 1.0  # the direct path
    return ir / ir.norm()


def add_reverb(audio: torch.Tensor, rt60: float, wet: float, sample_rate: int, g: torch.Generator) -> torch.Tensor:
    ir = synthetic_impulse_response(rt60, sample_rate, g)
    n = audio.shape[0] + ir.shape[0] - 1
    size = 1 << (n - 1).bit_length()
    reverberant = torch.fft.irfft(torch.fft.rfft(audio, size) * torch.fft.rfft(ir, size), size)[: audio.shape[0]]
    # keep the dry level comparable to the wet one
    reverberant = reverberant * (audio.norm() / reverberant.norm().clamp_min(1e-10))
    return (1 - wet) * audio + wet * reverberant


def spectral_tilt(audio: torch.Tensor, coef: float) -> torch.Tensor:
    """y[n] = x[n] - coef * x[n-1]: coef > 0 boosts highs (pre-emphasis), < 0 boosts lows."""
    prev = F.pad(audio, (1, 0))[:-1]
    out = audio - coef * prev
    return out * (audio.norm() / out.norm().clamp_min(1e-10))


def stretch(x: torch.Tensor, new_len: int) -> torch.Tensor:
    """Linear interpolation of x [N] or [N, C] along its first axis to ``new_len`` points."""
    squeeze = x.ndim == 1
    y = x.view(1, 1, -1) if squeeze else x.T.unsqueeze(0)
    y = F.interpolate(y, size=new_len, mode="linear", align_corners=True)
    return y.view(-1) if squeeze else y[0].T.contiguous()


def augment_clip(audio: torch.Tensor, blendshapes: torch.Tensor, cfg: AugmentConfig, g: torch.Generator, *,
                 sample_rate: int = SAMPLE_RATE, samples_per_frame: int = SAMPLES_PER_FRAME) -> tuple[torch.Tensor, torch.Tensor]:
    """One clip's audio [S] and blendshapes [L, C] -> augmented (audio [S'], blendshapes [L', C]).

    Draws happen in a fixed order whatever is enabled, so the generator's stream (and resumed
    runs) stay reproducible.
    """
    if not cfg.enabled:
        return audio, blendshapes
    draws = {name: _chance(g, getattr(cfg, f"{name}_prob")) for name in ("speed", "reverb", "tilt", "noise", "gain")}
    if draws["speed"]:
        factor = _uniform(g, *cfg.speed)
        frames = max(1, round(blendshapes.shape[0] / factor))
        blendshapes = stretch(blendshapes, frames) if blendshapes.shape[0] > 1 else blendshapes.expand(frames, -1).clone()
        audio = stretch(audio, frames * samples_per_frame)
    if draws["reverb"]:
        audio = add_reverb(audio, _uniform(g, *cfg.rt60_s), _uniform(g, *cfg.reverb_wet), sample_rate, g)
    if draws["tilt"]:
        audio = spectral_tilt(audio, _uniform(g, *cfg.tilt))
    if draws["noise"]:
        audio = add_noise(audio, _uniform(g, *cfg.snr_db), g)
    if draws["gain"]:
        audio = audio * 10 ** (_uniform(g, *cfg.gain_db) / 20)
    peak = float(audio.abs().max()) if audio.numel() else 0.0
    if peak > 1.0:
        audio = audio / peak
    if not math.isfinite(peak):
        raise ValueError("audio augmentation produced non-finite samples")
    return audio, blendshapes
