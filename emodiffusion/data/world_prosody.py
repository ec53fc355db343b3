"""Emotional prosody applied to real neutral speech with the WORLD vocoder (pyworld).

For training the emotion reader on human voices: a neutral clip is analysed into F0, spectral
envelope and aperiodicity; the F0 contour is shifted, its range scaled, a contour and a jitter
added; the envelope is scaled (energy) and tilted (more or less energy above 1 kHz); the frame
sequence is time-scaled (speech rate); then resynthesised. The per-emotion cue profiles
(``CUES``) follow the directions the literature reports (Juslin & Laukka 2003; Scherer 2003);
the magnitudes are our choice within the ranges those reviews give, listed in docs/performer.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from emodiffusion.audio.voice_shift import world_analysis, world_synthesis
from emodiffusion.emotions import EMOTIONS


@dataclass(frozen=True)
class Cue:
    f0_shift: float     # semitones, whole clip
    f0_range: float     # factor on the F0 deviation from the clip's mean (in semitones)
    rate: float         # speech-rate factor (> 1 faster)
    energy_db: float    # level change
    tilt_db: float      # change of the energy above 1 kHz (linear ramp 1 -> 4 kHz)
    contour: str        # "none", "fall", "rise", "arch", "peak_start"
    contour_st: float   # semitones the contour spans
    jitter_st: float    # standard deviation of a slow random F0 wobble (semitones)


CUES: dict[str, Cue] = {
    "neutral": Cue(0.0, 1.0, 1.0, 0.0, 0.0, "none", 0.0, 0.0),
    "angry": Cue(3.0, 1.4, 1.10, 6.0, 5.0, "fall", 3.0, 0.0),
    "happy": Cue(4.0, 1.5, 1.05, 3.0, 2.0, "arch", 3.0, 0.0),
    "sad": Cue(-2.0, 0.5, 0.80, -6.0, -4.0, "fall", 2.0, 0.0),
    "scared": Cue(5.0, 0.8, 1.15, 1.0, 3.0, "none", 0.0, 0.6),
    "surprised": Cue(5.0, 1.8, 1.0, 3.0, 2.0, "peak_start", 5.0, 0.0),
    "doubtful": Cue(0.0, 1.1, 0.90, -1.0, 0.0, "rise", 4.0, 0.2),
    "serious": Cue(-1.5, 0.7, 0.90, 2.0, 1.0, "fall", 1.0, 0.0),
    "proud": Cue(-1.0, 1.2, 0.85, 3.0, 1.0, "arch", 2.0, 0.0),
}
assert set(CUES) == set(EMOTIONS)


def _contour(kind: str, n: int) -> np.ndarray:
    u = np.linspace(0.0, 1.0, n)
    if kind == "fall":
        return 0.5 - u
    if kind == "rise":
        return u - 0.5
    if kind == "arch":
        return np.sin(np.pi * u) - 0.5
    if kind == "peak_start":
        return np.exp(-u / 0.2) - 0.2
    return np.zeros(n)


class WorldAnalysis:
    """One clip analysed once (the expensive part), re-synthesised with any cue."""

    def __init__(self, audio: np.ndarray, sample_rate: int):
        self.f0, self.sp, self.ap = world_analysis(np.ascontiguousarray(audio, dtype=np.float64), sample_rate)
        self.sample_rate = sample_rate

    def render(self, emotion: str, intensity: float, rng: np.random.Generator) -> np.ndarray:
        c = CUES[emotion]
        k = float(intensity)
        f0, sp, ap = self.f0.copy(), self.sp.copy(), self.ap.copy()
        voiced = f0 > 0
        st = 12.0 * np.log2(np.where(voiced, f0, 1.0) / 100.0)
        mean = st[voiced].mean()
        rng_factor = 1.0 + k * (c.f0_range - 1.0)
        wobble = np.convolve(rng.standard_normal(len(f0)), np.ones(20) / np.sqrt(20), mode="same") * c.jitter_st * k
        st = mean + k * c.f0_shift + rng_factor * (st - mean) + k * c.contour_st * _contour(c.contour, len(f0)) + wobble
        f0 = np.where(voiced, 100.0 * 2.0 ** (st / 12.0), 0.0)
        freqs = np.linspace(0, self.sample_rate / 2, sp.shape[1])
        ramp = np.clip((freqs - 1000.0) / 3000.0, 0.0, 1.0)
        sp = sp * 10.0 ** ((k * c.energy_db + k * c.tilt_db * ramp)[None, :] / 10.0)
        rate = 1.0 + k * (c.rate - 1.0)
        n_out = max(2, int(round(len(f0) / rate)))
        src = np.minimum(np.round(np.arange(n_out) * rate).astype(int), len(f0) - 1)
        y = world_synthesis(f0[src], sp[src], ap[src], self.sample_rate)
        peak = np.abs(y).max()
        return (y / peak * 0.9 if peak > 0.9 else y).astype(np.float32)  # scaled down, never clipped
