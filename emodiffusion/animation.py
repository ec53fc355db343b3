"""The one result type: an animation of the model's 51 ARKit channels at a frame rate.

The pipeline returns it, every reader of an animation file returns it, every writer takes its
parts. Fields beyond values and fps are optional and carried through conversions.
"""

from __future__ import annotations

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
