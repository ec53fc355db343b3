"""The one result type: an animation of the model's 51 ARKit channels at a frame rate.

The pipeline returns it, every reader of an animation file returns it, every writer takes its
parts. Fields beyond values and fps are optional and carried through conversions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from emodiffusion.blendshapes import MODEL_51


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
