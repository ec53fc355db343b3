"""The mouth brought to rest where the audio is silent (the pipeline's and the stream's gate)."""

from __future__ import annotations

import numpy as np


def silence_gate(frames: np.ndarray, envelope: np.ndarray, mouth: list[int], *,
                 floor_db: float = -50.0, relative_db: float = -35.0, ramp: int = 2) -> np.ndarray:
    """Bring the mouth to rest where the audio is silent.

    A frame is silent when its RMS is below ``floor_db`` dBFS and ``relative_db`` below the clip's
    loudest frame. Mouth channels move to 0 there, with a ``ramp``-frame linear fade on each side
    so the jaw closes and opens without a jump. The upper face is left alone: people blink and
    frown in silence too.
    """
    env = np.asarray(envelope, np.float64)
    if env.shape[0] != frames.shape[0]:
        raise ValueError(f"envelope has {env.shape[0]} frames, animation {frames.shape[0]}")
    gain = silence_gain(env, floor_db=floor_db, relative_db=relative_db, ramp=ramp)
    out = np.array(frames, dtype=np.float32, copy=True)
    out[:, mouth] *= gain[:, None].astype(np.float32)
    return out


def silence_gain(envelope: np.ndarray, *, floor_db: float = -50.0, relative_db: float = -35.0, ramp: int = 2,
                 peak_db=None) -> np.ndarray:
    """The mouth gain 0..1 per frame of ``silence_gate``.

    ``peak_db`` (a number or one per frame) replaces the loudest frame of ``envelope``: a stream
    knows only the audio heard so far (emodiffusion.stream passes the running peak).
    """
    db = 20 * np.log10(np.maximum(np.asarray(envelope, np.float64), 1e-10))
    peak = np.full_like(db, db.max(initial=-200.0)) if peak_db is None else np.broadcast_to(
        np.asarray(peak_db, np.float64), db.shape)
    silent = (db < floor_db) & np.where(peak > floor_db, db < peak + relative_db, True)
    keep = (~silent).astype(np.float64)
    if ramp > 0 and silent.any():
        # distance (in frames) to the nearest non-silent frame, capped: a soft gain 0..1
        idx = np.flatnonzero(keep > 0)
        dist = _nearest(np.arange(len(keep)), idx).astype(np.float64) if idx.size else np.full(len(keep), ramp + 1.0)
        return np.clip(1.0 - dist / (ramp + 1.0), 0.0, 1.0)
    return keep


def _nearest(pos: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Distance from each position to the nearest index in sorted ``idx``."""
    j = np.searchsorted(idx, pos)
    left = idx[np.clip(j - 1, 0, len(idx) - 1)]
    right = idx[np.clip(j, 0, len(idx) - 1)]
    return np.minimum(np.abs(pos - left), np.abs(right - pos))
