"""Hours of audio in flat memory: the pipeline's helpers that must not scale with the file.

The loudness envelope is computed chunk by chunk (never a float64 copy of the whole audio), and
a progress bar goes to stderr for files over a minute, only when stderr is a terminal.
"""

from __future__ import annotations

import sys

import numpy as np

from emodiffusion.audio.loading import SAMPLE_RATE

PROGRESS_MIN_SECONDS = 60.0
ENVELOPE_CHUNK_FRAMES = 25 * 60  # a minute at 25 fps


def chunked_envelope(audio: np.ndarray, frames: int, fps: float = 25.0, chunk: int = ENVELOPE_CHUNK_FRAMES) -> np.ndarray:
    """metrics.speech_envelope of the whole audio, computed a chunk of frames at a time (equal values)."""
    from emodiffusion.metrics import speech_envelope

    return np.concatenate([speech_envelope(audio, SAMPLE_RATE, fps, frames=min(chunk, frames - k), first_frame=k)
                           for k in range(0, frames, chunk)])


def progress_bar(iterable, *, seconds: float, enabled: bool | None = None, stream=None):
    """``iterable`` wrapped in a tqdm bar on stderr: by default only for audio longer than a minute
    and when stderr is a terminal (no bar lines in logs or pipes)."""
    stream = sys.stderr if stream is None else stream
    if enabled is None:
        enabled = seconds > PROGRESS_MIN_SECONDS and hasattr(stream, "isatty") and stream.isatty()
    if not enabled:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, desc=f"animating {seconds / 60:.1f} min", unit="batch", file=stream, leave=False)
