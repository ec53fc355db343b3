"""Audio of any length: overlapping windows joined by a raised-cosine crossfade; silence gating.

The model is trained on windows of ``window`` frames (4 s by default). Longer audio is cut into
windows that overlap by ``overlap`` frames; the last window is aligned to the end so no window is
shorter than the others. In each overlap the earlier window fades out and the later fades in with
weights w(i) = (1 - cos(pi (i + 1) / (overlap + 1))) / 2, so the result moves from one window's
curve to the other's gradually: the change across a join frame is bounded by the larger of the two
windows' own frame-to-frame changes plus |a - b| * max_i (w(i+1) - w(i)), which for a 25-frame
overlap is at most 6.3 % of the difference between the two windows there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Window:
    start: int
    stop: int

    @property
    def length(self) -> int:
        return self.stop - self.start


def default_overlap(window: int) -> int:
    """The crossfade used unless a checkpoint says otherwise: a quarter of the window (at least 1)."""
    return max(1, window // 4)


def plan_windows(frames: int, window: int, overlap: int) -> list[Window]:
    """Windows covering [0, frames): equal length ``window`` (one shorter window if frames < window)."""
    if frames <= 0:
        raise ValueError(f"nothing to animate: {frames} frames")
    if window <= 0 or not 0 <= overlap < window:
        raise ValueError(f"need window > 0 and 0 <= overlap < window, got window={window}, overlap={overlap}")
    if frames <= window:
        return [Window(0, frames)]
    hop = window - overlap
    starts = list(range(0, frames - window, hop)) + [frames - window]
    return [Window(s, s + window) for s in starts]


def crossfade_weights(n: int) -> np.ndarray:
    """Weights of the LATER window over an overlap of n frames (strictly between 0 and 1)."""
    i = np.arange(n, dtype=np.float64)
    return (1.0 - np.cos(np.pi * (i + 1) / (n + 1))) / 2.0


def join_windows(windows: list[Window], outputs: list[np.ndarray], frames: int) -> np.ndarray:
    """Stitch per-window outputs [length, C] into one [frames, C] sequence."""
    if len(windows) != len(outputs):
        raise ValueError(f"{len(windows)} windows but {len(outputs)} outputs")
    channels = outputs[0].shape[1]
    out = np.zeros((frames, channels), dtype=np.float64)
    covered = 0  # frames [0, covered) hold final values from earlier windows
    for w, y in zip(windows, outputs):
        if y.shape != (w.length, channels):
            raise ValueError(f"window {w}: output shape {y.shape}, expected {(w.length, channels)}")
        n_overlap = max(0, covered - w.start)
        if n_overlap:
            wt = crossfade_weights(n_overlap)[:, None]
            out[w.start:covered] = (1 - wt) * out[w.start:covered] + wt * y[:n_overlap]
        out[covered:w.stop] = y[n_overlap:]
        covered = w.stop
    return out.astype(np.float32)


class WindowJoiner:
    """``join_windows`` one window at a time, for audio of any length: frames are handed back as
    soon as no later window can reach them (they lie before the next window's start), so only
    the pending overlap is held. The same arithmetic in the same order as join_windows: equal
    results, bit for bit."""

    def __init__(self, windows: list[Window], frames: int, channels: int):
        self.windows, self.frames, self.channels = windows, frames, channels
        self.index = 0        # the next window to add
        self.done = 0         # frames [0, done) handed back
        self.covered = 0      # frames [done, covered) pending in self.tail (float64)
        self.tail = np.zeros((0, channels), dtype=np.float64)

    def add(self, y: np.ndarray) -> np.ndarray:
        """The next window's output [length, C] -> the frames that became final [k, C] (float32)."""
        if self.index >= len(self.windows):
            raise ValueError(f"all {len(self.windows)} windows were already added")
        w = self.windows[self.index]
        if y.shape != (w.length, self.channels):
            raise ValueError(f"window {w}: output shape {y.shape}, expected {(w.length, self.channels)}")
        buf = np.zeros((w.stop - self.done, self.channels), dtype=np.float64)
        buf[: self.covered - self.done] = self.tail
        n_overlap = max(0, self.covered - w.start)
        a = w.start - self.done
        if n_overlap:
            wt = crossfade_weights(n_overlap)[:, None]
            buf[a:a + n_overlap] = (1 - wt) * buf[a:a + n_overlap] + wt * y[:n_overlap]
        buf[a + n_overlap:] = y[n_overlap:]
        self.covered = w.stop
        self.index += 1
        final = self.windows[self.index].start if self.index < len(self.windows) else self.frames
        k = final - self.done
        self.tail, self.done = buf[k:], final
        return buf[:k].astype(np.float32)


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
    db = 20 * np.log10(np.maximum(env, 1e-10))
    peak = db.max(initial=-200.0)
    silent = (db < floor_db) & (db < peak + relative_db) if peak > floor_db else db < floor_db
    keep = (~silent).astype(np.float64)
    if ramp > 0 and silent.any():
        # distance (in frames) to the nearest non-silent frame, capped: a soft gain 0..1
        idx = np.flatnonzero(keep > 0)
        dist = _nearest(np.arange(len(keep)), idx).astype(np.float64) if idx.size else np.full(len(keep), ramp + 1.0)
        gain = np.clip(1.0 - dist / (ramp + 1.0), 0.0, 1.0)
    else:
        gain = keep
    out = np.array(frames, dtype=np.float32, copy=True)
    out[:, mouth] *= gain[:, None].astype(np.float32)
    return out


def _nearest(pos: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Distance from each position to the nearest index in sorted ``idx``."""
    j = np.searchsorted(idx, pos)
    left = idx[np.clip(j - 1, 0, len(idx) - 1)]
    right = idx[np.clip(j, 0, len(idx) - 1)]
    return np.minimum(np.abs(pos - left), np.abs(right - pos))
