"""The performer: the ground-truth face of a synthetic clip.

Inputs are only what a model could also get from the clip: the phoneme events (names and
times), the 16 kHz audio (its loudness and pitch), the emotion schedule and a seeded random
generator (for the motion the audio does not determine). Output: [frames, 51] blendshapes in
model51 order at 25 fps. docs/performer.md describes every part.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from emodiffusion.audio.loading import SAMPLE_RATE
from emodiffusion.blendshapes import NUM_CHANNELS, channel_index
from emodiffusion.data.corpus import FPS, frames_for_duration
from emodiffusion.data.synth import features
from emodiffusion.data.synth.upper_face import upper_face
from emodiffusion.data.synth.visemes import coarticulated_mouth, segments_from_phones
from emodiffusion.emotions import EMOTIONS, normalize_emotion

# Channels that open with the jaw and so grow with loudness (louder speech opens wider).
_JAW_DRIVEN = [channel_index(n) for n in ("jawOpen", "mouthLowerDownLeft", "mouthLowerDownRight")]
LOUDNESS_REF_DB = -24.0   # loudness of ordinary speech in the corpus audio (dB re full scale)
LOUDNESS_SPAN_DB = 18.0   # dB over the reference that open the jaw 100% wider
CROSSFADE_S = 0.4         # an emotion change blends over this long


@dataclass(frozen=True)
class EmotionSegment:
    start_frame: int
    end_frame: int   # exclusive
    emotion: str
    intensity: float

    def to_json(self) -> list:
        return [self.start_frame, self.end_frame, self.emotion, self.intensity]


def check_schedule(schedule: list[EmotionSegment], n_frames: int) -> None:
    """The schedule must tile frames 0..n_frames with known emotions and intensities in 0..1."""
    if not schedule:
        raise ValueError("emotion schedule is empty")
    expected = 0
    for i, seg in enumerate(schedule):
        normalize_emotion(seg.emotion, where=f"emotion schedule segment {i}")
        if seg.start_frame != expected or seg.end_frame <= seg.start_frame:
            raise ValueError(f"emotion schedule segment {i} covers frames {seg.start_frame}..{seg.end_frame}; "
                             f"expected it to start at {expected} and be non-empty")
        if not 0.0 <= seg.intensity <= 1.0:
            raise ValueError(f"emotion schedule segment {i}: intensity {seg.intensity} outside 0..1")
        expected = seg.end_frame
    if expected != n_frames:
        raise ValueError(f"emotion schedule ends at frame {expected} but the clip has {n_frames} frames")


def emotion_strength(schedule: list[EmotionSegment], n_frames: int, fps: float = FPS) -> np.ndarray:
    """[frames, 9] weight of each emotion (intensity where it holds, cross-faded at changes)."""
    check_schedule(schedule, n_frames)
    hard = np.zeros((n_frames, len(EMOTIONS)))
    for seg in schedule:
        hard[seg.start_frame:seg.end_frame, EMOTIONS.index(normalize_emotion(seg.emotion))] = seg.intensity
    width = max(1, int(round(CROSSFADE_S * fps)))
    if len(schedule) == 1 or width < 2:
        return hard
    kernel = np.hanning(width + 2)[1:-1]
    kernel /= kernel.sum()
    padded = np.pad(hard, ((width, width), (0, 0)), mode="edge")
    soft = np.stack([np.convolve(padded[:, j], kernel, mode="same") for j in range(hard.shape[1])], axis=1)
    return soft[width:-width]


def perform(
    phones: list[tuple[str, float, float]],
    audio: np.ndarray,
    schedule: list[EmotionSegment],
    rng: np.random.Generator,
    *,
    sample_rate: int = SAMPLE_RATE,
    fps: float = FPS,
) -> np.ndarray:
    """Blendshapes [frames, 51] for 16 kHz ``audio`` whose phonemes are ``phones``.

    ``phones``: (eSpeak IPA name, start s, end s); '' is a pause. Frames cover the audio
    (``frames_for_duration``); frame k sits at k / fps.
    """
    if sample_rate != SAMPLE_RATE:
        raise ValueError(f"the performer listens to {SAMPLE_RATE} Hz audio, got {sample_rate} Hz")
    n = frames_for_duration(len(audio) / sample_rate, fps)
    times = np.arange(n) / fps
    loud = features.loudness_db(audio, n, fps, sample_rate)
    f0 = features.pitch_hz(audio, n, fps, sample_rate)

    mouth = coarticulated_mouth(segments_from_phones(phones), times)
    # Loudness (smoothed over 3 frames) scales how far the jaw opens.
    smooth_loud = np.convolve(np.pad(loud, 1, mode="edge"), np.ones(3) / 3, mode="valid")
    gain = np.clip(1.0 + (smooth_loud - LOUDNESS_REF_DB) / LOUDNESS_SPAN_DB, 0.55, 1.5)
    mouth[:, _JAW_DRIVEN] *= gain[:, None]

    strength = emotion_strength(schedule, n, fps)
    face = mouth + upper_face(strength=strength, emotions=EMOTIONS, f0=f0, loudness=loud, fps=fps, rng=rng)
    # ARKit weights live in 0..1; the sums of expression, visemes and blinks may pass it.
    out = np.clip(face, 0.0, 1.0).astype(np.float32)
    assert out.shape == (n, NUM_CHANNELS)
    return out
