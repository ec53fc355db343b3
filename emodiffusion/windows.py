"""Long audio as windows of the training length, joined by a crossfade.

The model is trained on windows of ``window`` frames; longer audio is cut into windows that
overlap by ``overlap`` frames, the last aligned to the end so no window is shorter than the
others (``plan_windows``). In each overlap the earlier window fades out and the later fades in
with weights w(i) = (1 - cos(pi (i + 1) / (overlap + 1))) / 2, so the change across a join frame
is bounded by the larger of the two windows' own frame-to-frame changes plus
|a - b| * max_i (w(i+1) - w(i)), which for a 25-frame overlap is at most 6.3 % of the difference
between the two windows there. ``WindowJoiner`` joins them one at a time, holding only the
pending overlap, so hours of audio stay in flat memory.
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


def crossfade(earlier: np.ndarray, later: np.ndarray) -> np.ndarray:
    """The overlap of two windows [n, C]: the earlier fades out while the later fades in (float64)."""
    wt = crossfade_weights(len(earlier))[:, None]
    return (1 - wt) * np.asarray(earlier, np.float64) + wt * np.asarray(later, np.float64)


def join_windows(windows: list[Window], outputs: list[np.ndarray], frames: int) -> np.ndarray:
    """Stitch per-window outputs [length, C] into one [frames, C] sequence (``WindowJoiner`` at once)."""
    if len(windows) != len(outputs):
        raise ValueError(f"{len(windows)} windows but {len(outputs)} outputs")
    joiner = WindowJoiner(windows, frames, outputs[0].shape[1])
    return np.concatenate([joiner.add(y) for y in outputs])


class WindowJoiner:
    """Windows joined one at a time, for audio of any length: frames are handed back as soon as no
    later window can reach them (they lie before the next window's start), so only the pending
    overlap is held (tests/test_long_audio.py checks it against a whole-sequence join)."""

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
            buf[a:a + n_overlap] = crossfade(buf[a:a + n_overlap], y[:n_overlap])
        buf[a + n_overlap:] = y[n_overlap:]
        self.covered = w.stop
        self.index += 1
        final = self.windows[self.index].start if self.index < len(self.windows) else self.frames
        k = final - self.done
        self.tail, self.done = buf[k:], final
        return buf[:k].astype(np.float32)
