"""Pitch and formant changes of a recorded voice by WORLD analysis / resynthesis (``pyworld``).

The signal is split into F0, spectral envelope and aperiodicity (DIO + StoneMask, CheapTrick,
D4C at 5 ms frames); the F0 track is moved (level in semitones, range around its mean log
F0) and / or the envelope warped along frequency (formants move by ``formant_ratio``), then
resynthesised. Duration and timing stay as they were, so phone times and blendshape frames
still match. Every step is deterministic.
"""

from __future__ import annotations

import warnings

import numpy as np

FRAME_PERIOD_MS = 5.0
INSTALL_HINT = "pip install pyworld (the emodiffusion[voices] extra; it compiles a small C++ library)"


def _import():
    # pyworld 0.3.5 imports pkg_resources, which warns on every import (one per worker process).
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        import pyworld
    return pyworld


def have_pyworld() -> bool:
    try:
        _import()
    except ImportError:
        return False
    return True


def _pyworld():
    try:
        return _import()
    except ImportError as exc:
        raise RuntimeError(f"pitch / formant shifting needs pyworld: {INSTALL_HINT}") from exc


def world_analysis(x: np.ndarray, sample_rate: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """WORLD's analysis of float64 mono ``x`` at FRAME_PERIOD_MS frames: (F0, spectral envelope,
    aperiodicity), as ``world_synthesis`` takes them back."""
    pw = _pyworld()
    f0, t = pw.dio(x, sample_rate, frame_period=FRAME_PERIOD_MS)
    f0 = pw.stonemask(x, f0, t, sample_rate)
    return f0, pw.cheaptrick(x, f0, t, sample_rate), pw.d4c(x, f0, t, sample_rate)


def world_synthesis(f0: np.ndarray, sp: np.ndarray, ap: np.ndarray, sample_rate: int) -> np.ndarray:
    return _pyworld().synthesize(np.ascontiguousarray(f0), np.ascontiguousarray(sp), np.ascontiguousarray(ap),
                                 sample_rate, frame_period=FRAME_PERIOD_MS)


def shift_voice(audio: np.ndarray, sample_rate: int, *, semitones: float = 0.0, range_scale: float = 1.0,
                formant_ratio: float = 1.0) -> np.ndarray:
    """``audio`` (float mono) with F0 moved by ``semitones``, its spread around the mean log F0
    scaled by ``range_scale`` and the formants scaled by ``formant_ratio``; same length."""
    if formant_ratio <= 0 or range_scale < 0:
        raise ValueError(f"formant_ratio must be > 0 and range_scale >= 0, got {formant_ratio}, {range_scale}")
    x = np.ascontiguousarray(audio, dtype=np.float64)
    if semitones == 0.0 and range_scale == 1.0 and formant_ratio == 1.0 or len(x) == 0:
        return np.asarray(audio, dtype=np.float32)
    f0, sp, ap = world_analysis(x, sample_rate)
    voiced = f0 > 0
    if voiced.any():
        logf = np.log(f0[voiced])
        centre = logf.mean()
        f0 = f0.copy()
        f0[voiced] = np.exp(centre + (logf - centre) * range_scale) * 2.0 ** (semitones / 12.0)
    if formant_ratio != 1.0:
        bins = np.arange(sp.shape[1], dtype=np.float64)
        src = bins / formant_ratio  # the envelope at f comes from f / ratio: formants move up when > 1
        sp = np.stack([np.interp(src, bins, row, right=row[-1]) for row in sp])
    y = world_synthesis(f0, sp, ap, sample_rate)
    y = y[:len(x)] if len(y) >= len(x) else np.pad(y, (0, len(x) - len(y)))
    return y.astype(np.float32)
