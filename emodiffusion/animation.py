"""The one result type: an animation of the model's 51 ARKit channels at a frame rate.

The pipeline returns it, every reader of an animation file returns it, every writer takes its
parts. Fields beyond values and fps are optional and carried through conversions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from emodiffusion.blendshapes import MODEL_51
from emodiffusion.emotions import EMOTIONS, NUM_EMOTIONS


@dataclass
class EmotionTrack:
    """What emotion the voice carried: per reader window, probabilities over the nine emotions."""

    times: np.ndarray           # float32 [N] seconds, each window's centre
    probabilities: np.ndarray   # float32 [N, 9], emotions.EMOTIONS order, rows sum to 1
    intensity: np.ndarray       # float32 [N] in 0..1

    names = EMOTIONS

    def __post_init__(self):
        n = len(self.times)
        if self.probabilities.shape != (n, NUM_EMOTIONS) or self.intensity.shape != (n,):
            raise ValueError(f"emotion track: need times [N], probabilities [N, {NUM_EMOTIONS}], intensity [N]; "
                             f"got {list(self.times.shape)}, {list(self.probabilities.shape)}, "
                             f"{list(self.intensity.shape)}")

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(probabilities [len(t), 9], intensity [len(t)]) linearly interpolated at times t."""
        p = np.stack([np.interp(t, self.times, self.probabilities[:, k]) for k in range(NUM_EMOTIONS)], 1)
        return p / p.sum(1, keepdims=True), np.interp(t, self.times, self.intensity)

    def summary(self) -> str:
        """One line: the leading emotion of each stretch, e.g. ``angry 0.71 (intensity 0.8), then neutral from 3.2 s``."""
        top = self.probabilities.argmax(1)
        parts, start = [], 0
        for i in range(1, len(top) + 1):
            if i == len(top) or top[i] != top[start]:
                p = float(self.probabilities[start:i, top[start]].mean())
                inten = float(self.intensity[start:i].mean())
                text = f"{EMOTIONS[top[start]]} {p:.2f} (intensity {inten:.1f})"
                parts.append(text if not parts else f"then {text} from {self.times[start]:.1f} s")
                start = i
        return ", ".join(parts)


@dataclass
class Animation:
    values: np.ndarray                   # float32 [T, 51], blendshapes.MODEL_51 order
    fps: float
    rotations: np.ndarray | None = None  # float32 [T, 9], blendshapes.LIVE_LINK_ROTATIONS order
    source_format: str = ""              # the file format it was read from ("" when generated)
    clamped: int = 0                     # generated values outside 0..1 that were brought into range
    clamp_excess: float = 0.0            # how far the farthest of them was outside 0..1
    # A Live Link Face take's own timecodes ("hh:mm:ss:ff.fff", one per frame) and their frame
    # rate (60 for the takes that step by 2 at 30 samples a second): written back unchanged.
    timecodes: tuple[str, ...] | None = None
    timecode_fps: float | None = None
    notes: tuple[str, ...] = ()          # what a reader had to do to the file's data (said, not hidden)
    emotion: EmotionTrack | None = None  # what the voice carried (the pipeline's reader), if read

    names = MODEL_51                     # the channel order of ``values`` (fixed)

    @property
    def frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def duration(self) -> float:
        return self.values.shape[0] / self.fps


def resample_linear(values: np.ndarray, fps_in: float, fps_out: float, frames_out: int | None = None) -> np.ndarray:
    """Linear interpolation of [T, C] curves from ``fps_in`` onto the grid t = k / fps_out.

    The new grid starts at 0 and covers the whole clip: when the old last frame falls between
    two new samples, the last new sample (less than one new frame later) holds the final value,
    so that the animation never ends before the audio does. ``frames_out`` sets the length
    instead (the inference pipeline sizes it from the audio); values are held past the ends.
    """
    values = np.asarray(values)
    if fps_in == fps_out and frames_out in (None, len(values)):
        return values.copy()
    duration = (len(values) - 1) / fps_in
    n_out = frames_out if frames_out is not None else int(math.ceil(duration * fps_out - 1e-6)) + 1
    t_in = np.arange(len(values)) / fps_in
    t_out = np.arange(n_out) / fps_out
    out = np.empty((n_out, values.shape[1]), dtype=values.dtype)
    for c in range(values.shape[1]):
        out[:, c] = np.interp(t_out, t_in, values[:, c])
    return out
