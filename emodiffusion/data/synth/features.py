"""Per-frame loudness and pitch of 16 kHz speech: what the performer may hear of the voice.

Both are computed from the audio alone (no access to the synthesiser's settings), so a model
that listens to the same audio can in principle recover everything the performer used.
"""

from __future__ import annotations

import numpy as np

from emodiffusion.audio.loading import SAMPLE_RATE

WINDOW = 1024          # samples (64 ms at 16 kHz): two periods of an 60 Hz voice
F0_MIN, F0_MAX = 60.0, 500.0
VOICING_THRESHOLD = 0.45  # normalised autocorrelation peak that counts as voiced
SILENCE_DB = -50.0        # frames quieter than this (dB re full scale) are silent


def frame_windows(audio: np.ndarray, n_frames: int, fps: float, sr: int = SAMPLE_RATE) -> np.ndarray:
    """[n_frames, WINDOW] slices of ``audio`` centred on the frame times k / fps (zero padded)."""
    audio = np.asarray(audio, dtype=np.float32)
    half = WINDOW // 2
    padded = np.concatenate([np.zeros(half, np.float32), audio, np.zeros(WINDOW, np.float32)])
    centres = np.round(np.arange(n_frames) * sr / fps).astype(np.int64)
    idx = centres[:, None] + np.arange(WINDOW)[None, :]
    idx = np.minimum(idx, len(padded) - 1)
    return padded[idx]


def loudness_db(audio: np.ndarray, n_frames: int, fps: float, sr: int = SAMPLE_RATE) -> np.ndarray:
    """RMS level of each frame's window in dB re full scale (floor -100 dB)."""
    win = frame_windows(audio, n_frames, fps, sr) * np.hanning(WINDOW).astype(np.float32)
    rms = np.sqrt(np.mean(win.astype(np.float64) ** 2, axis=1) / 0.375)  # 0.375: Hann power
    return (20.0 * np.log10(np.maximum(rms, 1e-5))).astype(np.float32)


def pitch_hz(audio: np.ndarray, n_frames: int, fps: float, sr: int = SAMPLE_RATE) -> np.ndarray:
    """F0 of each frame by normalised autocorrelation; 0 where unvoiced or silent."""
    win = frame_windows(audio, n_frames, fps, sr).astype(np.float64)
    win = (win - win.mean(axis=1, keepdims=True)) * np.hanning(WINDOW)
    spec = np.fft.rfft(win, n=2 * WINDOW, axis=1)
    ac = np.fft.irfft(np.abs(spec) ** 2, axis=1)[:, :WINDOW]
    # Divide by the autocorrelation of the window itself so long lags are not penalised.
    w = np.hanning(WINDOW)
    wac = np.fft.irfft(np.abs(np.fft.rfft(w, n=2 * WINDOW)) ** 2)[:WINDOW]
    ac = ac / np.maximum(wac[None, :], 1e-9)
    energy = ac[:, 0]
    lo, hi = int(sr / F0_MAX), int(sr / F0_MIN)
    lags = np.argmax(ac[:, lo:hi], axis=1) + lo
    peak = ac[np.arange(n_frames), lags] / np.maximum(energy, 1e-12)
    voiced = (peak > VOICING_THRESHOLD) & (loudness_db(audio, n_frames, fps, sr) > SILENCE_DB + 15)
    return np.where(voiced, sr / lags, 0.0).astype(np.float32)
