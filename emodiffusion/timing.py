"""The project's time grid, defined once: everything else imports these.

Audio is 16 kHz mono; animation frames are 25 per second, so a frame covers 640 samples; the model
trains on (and the pipeline animates) windows of 100 frames (4 s). A model may be configured for
another rate (``model.audio.fps`` / ``sample_rate``): the pipeline then follows the model's.
"""

from __future__ import annotations

SAMPLE_RATE = 16000   # Hz: what the model, wav2vec2 and the corpus use
FPS = 25              # animation frames per second of the corpus and the default model
WINDOW_FRAMES = 100   # the training crop and the inference window (4 s at 25 fps)


def samples_per_frame(sample_rate: float = SAMPLE_RATE, fps: float = FPS) -> float:
    """Audio samples per animation frame (640 at 16 kHz and 25 fps; not always an integer)."""
    return sample_rate / fps


SAMPLES_PER_FRAME = round(samples_per_frame())   # 640


def default_overlap(window: int) -> int:
    """The crossfade between inference windows unless a checkpoint says otherwise: a quarter of
    the window (at least 1 frame)."""
    return max(1, window // 4)
