"""Training-time audio augmentation, per clip, with all randomness from one torch.Generator.

Each effect is applied with its own probability: additive noise at a random SNR, reverberation
with a synthetic exponentially decaying impulse response, gain, spectral tilt, speed
perturbation, band limits (a random low-pass and high-pass), pitch shift and formant shift
(WORLD resynthesis, ``voice_shift.py``: timing unchanged). Speed perturbation changes the
clip's duration, so it also time-stretches the blendshapes to keep mouth and sound in sync
(``augment_clip`` returns both). Band limits, pitch and formant shift default to probability
0 (off), so existing configs draw and do exactly what they did before.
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
    band_prob: float = 0.0
    lowpass_hz: list = field(default_factory=lambda: [3000.0, 7000.0])   # telephone .. wideband
    highpass_hz: list = field(default_factory=lambda: [50.0, 400.0])
    pitch_prob: float = 0.0
    pitch_semitones: list = field(default_factory=lambda: [-3.0, 3.0])
    formant_prob: float = 0.0
    formant_ratio: list = field(default_factory=lambda: [0.9, 1.12])      # < 1 a longer vocal tract

    def validate(self, where: str = "augment") -> None:
        for name in ("noise_prob", "reverb_prob", "gain_prob", "tilt_prob", "speed_prob", "band_prob", "pitch_prob",
                     "formant_prob"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"{where}.{name}: must be a probability in [0, 1], got {v!r}")
        for name in ("snr_db", "rt60_s", "reverb_wet", "gain_db", "tilt", "speed", "lowpass_hz", "highpass_hz",
                     "pitch_semitones", "formant_ratio"):
            v = getattr(self, name)
            if not (isinstance(v, (list, tuple)) and len(v) == 2 and v[0] <= v[1]):
                raise ConfigError(f"{where}.{name}: must be a [low, high] pair with low <= high, got {v!r}")
        if self.speed[0] <= 0 or self.rt60_s[0] <= 0:
            raise ConfigError(f"{where}: speed and rt60_s must be > 0")
        if not (-1 < self.tilt[0] and self.tilt[1] < 1):
            raise ConfigError(f"{where}.tilt: coefficients must lie in (-1, 1)")
        if self.highpass_hz[0] < 0 or self.highpass_hz[1] >= self.lowpass_hz[0] or self.lowpass_hz[1] > 8000:
            raise ConfigError(f"{where}: need 0 <= highpass_hz < lowpass_hz <= 8000 (Nyquist at 16 kHz), "
                              f"got highpass_hz {self.highpass_hz}, lowpass_hz {self.lowpass_hz}")
        if self.formant_ratio[0] <= 0:
            raise ConfigError(f"{where}.formant_ratio: must be > 0, got {self.formant_ratio}")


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


def band_limit(audio: torch.Tensor, low_hz: float, high_hz: float, sample_rate: int,
               taper_hz: float = 100.0) -> torch.Tensor:
    """Keep ``low_hz .. high_hz``: an FFT mask with raised-cosine edges ``taper_hz`` wide placed
    outside the band, so everything beyond the taper is removed."""
    n = audio.shape[0]
    if n == 0:
        return audio
    size = 1 << (max(n, 2) - 1).bit_length()
    f = torch.fft.rfftfreq(size, 1.0 / sample_rate)
    mask = torch.ones_like(f)
    above = ((f - high_hz) / taper_hz).clamp(0, 1)
    below = ((low_hz - f) / taper_hz).clamp(0, 1) if low_hz > 0 else torch.zeros_like(f)
    mask = mask * 0.5 * (1 + torch.cos(math.pi * above)) * 0.5 * (1 + torch.cos(math.pi * below))
    return torch.fft.irfft(torch.fft.rfft(audio, size) * mask.to(audio.dtype), size)[:n]


def shift_voice(audio: torch.Tensor, sample_rate: int, *, semitones: float = 0.0,
                formant_ratio: float = 1.0) -> torch.Tensor:
    """Pitch and / or formant shift with the timing kept (see ``voice_shift.shift_voice``)."""
    from emodiffusion.audio.voice_shift import shift_voice as world_shift

    out = world_shift(audio.detach().cpu().numpy(), sample_rate, semitones=semitones, formant_ratio=formant_ratio)
    return torch.from_numpy(out).to(audio.dtype)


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
    # New effects come last and draw nothing at probability 0: old configs keep their stream.
    names = ("speed", "reverb", "tilt", "noise", "gain", "band", "pitch", "formant")
    draws = {name: _chance(g, getattr(cfg, f"{name}_prob")) for name in names}
    if draws["pitch"] or draws["formant"]:  # a different voice first, then the room and channel
        semitones = _uniform(g, *cfg.pitch_semitones) if draws["pitch"] else 0.0
        ratio = _uniform(g, *cfg.formant_ratio) if draws["formant"] else 1.0
        audio = shift_voice(audio, sample_rate, semitones=semitones, formant_ratio=ratio)
    if draws["speed"]:
        factor = _uniform(g, *cfg.speed)
        frames = max(1, round(blendshapes.shape[0] / factor))
        blendshapes = stretch(blendshapes, frames) if blendshapes.shape[0] > 1 else blendshapes.expand(frames, -1).clone()
        audio = stretch(audio, frames * samples_per_frame)
    if draws["reverb"]:
        audio = add_reverb(audio, _uniform(g, *cfg.rt60_s), _uniform(g, *cfg.reverb_wet), sample_rate, g)
    if draws["tilt"]:
        audio = spectral_tilt(audio, _uniform(g, *cfg.tilt))
    if draws["band"]:
        audio = band_limit(audio, _uniform(g, *cfg.highpass_hz), _uniform(g, *cfg.lowpass_hz), sample_rate)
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
