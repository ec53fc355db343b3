"""How the emotion conditions the denoisers: read from the voice, given, or a blend of the two.

    --emotion auto          the reader's probabilities per window, as soft weights over the nine
                            label embeddings, with the read intensity
    --emotion none          audio only (the null condition)
    --emotion NAME          that emotion in every window, intensity --intensity (default 1)
    --emotion NAME:W        a blend: weights W * onehot(NAME) + (1 - W) * read probabilities, and
                            intensity W * given + (1 - W) * read, per window (0 <= W <= 1)

The weights condition the model through ``EmotionEmbedding``'s soft form: the same weighted sum
of the label embeddings (a one-hot row equals the hard label), so a blend interpolates the
emotion embeddings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from emodiffusion.animation import EmotionTrack
from emodiffusion.emotions import EMOTIONS, NUM_EMOTIONS, normalize_emotion

STEERING_MODES = ("auto", "none", "given", "blend")


class EmotionOptionError(ValueError):
    """A bad --emotion / --intensity value; the message names the option."""


@dataclass(frozen=True)
class EmotionRequest:
    mode: str                       # STEERING_MODES
    emotion: str | None = None      # given / blend
    intensity: float | None = None  # given / blend (None: 1 for given, the read one's weight for blend)
    weight: float = 1.0             # blend: the given emotion's weight against the read one

    @property
    def needs_reader(self) -> bool:
        return self.mode in ("auto", "blend")


NO_EMOTION = EmotionRequest("none")   # audio only: what the pipeline does when no emotion is asked


def parse_emotion(value: str | None, intensity: float | None = None) -> EmotionRequest:
    """``--emotion`` and ``--intensity`` -> a request; refuses bad values naming the option."""
    if intensity is not None:
        if not isinstance(intensity, (int, float)) or not np.isfinite(intensity) or not 0.0 <= intensity <= 1.0:
            raise EmotionOptionError(f"--intensity must be a number in 0..1, got {intensity!r}")
    text = "auto" if value is None else str(value).strip()
    key = text.lower()
    if key in ("auto", "none", "off"):
        if intensity is not None:
            raise EmotionOptionError(f"--intensity needs --emotion NAME or NAME:WEIGHT (not {key!r})")
        return EmotionRequest("none" if key in ("none", "off") else "auto")
    name, sep, w = text.partition(":")
    try:
        emotion = normalize_emotion(name)
    except ValueError:
        raise EmotionOptionError(f"--emotion: unknown emotion {name!r}; expected auto, none, one of "
                                 f"{', '.join(EMOTIONS)}, or NAME:WEIGHT (e.g. angry:0.6)") from None
    if emotion is None:
        raise EmotionOptionError(f"--emotion: {text!r} names no emotion; use none for audio only")
    if not sep:
        return EmotionRequest("given", emotion, intensity)
    try:
        weight = float(w)
    except ValueError:
        weight = float("nan")
    if not np.isfinite(weight) or not 0.0 <= weight <= 1.0:
        raise EmotionOptionError(f"--emotion: malformed blend {text!r}; expected NAME:WEIGHT with WEIGHT a "
                                 "number in 0..1 (the given emotion's weight against the read one)")
    return EmotionRequest("blend", emotion, intensity, weight)


def condition(request: EmotionRequest, track: EmotionTrack | None, times: np.ndarray):
    """(weights [W, 9], intensity [W]) at the generation windows' centre times, or None for audio only."""
    n = len(times)
    if request.mode == "none":
        return None
    if request.needs_reader and track is None:
        raise EmotionOptionError(f"--emotion {request.mode} needs an emotion reader, and none was loaded "
                                 "(the pipeline folder has no emotion_reader.safetensors)")
    if request.mode == "given":
        w = np.zeros((n, NUM_EMOTIONS))
        w[:, EMOTIONS.index(request.emotion)] = 1.0
        return w, np.full(n, 1.0 if request.intensity is None else request.intensity)
    probs, inten = track.at(np.asarray(times, np.float64))
    if request.mode == "auto":
        return probs, inten
    onehot = np.zeros(NUM_EMOTIONS)
    onehot[EMOTIONS.index(request.emotion)] = 1.0
    given_i = 1.0 if request.intensity is None else request.intensity
    k = request.weight
    return k * onehot[None] + (1 - k) * probs, k * given_i + (1 - k) * inten


def given_condition(emotion: str | None, intensity: float | None, conditioned: bool) -> tuple[int, float] | None:
    """(label index, intensity) of a given emotion, or None for audio only (the streaming path,
    which cannot read the whole file first). ``conditioned``: the checkpoint takes an emotion."""
    request = request_for(emotion, intensity, conditioned)
    if request.mode == "none":
        return None
    if request.mode != "given":
        raise EmotionOptionError(f"--emotion {emotion}: give an emotion NAME here (auto and blends read the whole file)")
    return EMOTIONS.index(request.emotion), 1.0 if request.intensity is None else request.intensity


def request_for(emotion: str | None, intensity: float | None, conditioned: bool) -> EmotionRequest:
    """The pipeline's request: audio only when nothing is asked; refused when the checkpoint
    (``conditioned``: trained with an emotion condition) cannot take the one asked for."""
    request = NO_EMOTION if emotion is None and intensity is None else parse_emotion(emotion, intensity)
    if request.mode != "none" and not conditioned:
        raise EmotionOptionError("this checkpoint was trained without emotion conditioning: --emotion needs a model "
                                 "trained with denoiser.emotion_conditioning=true (or --emotion none)")
    return request


def window_condition(request: EmotionRequest, cond, start: int, stop: int):
    """The condition of generation windows [start, stop) for ``EmoDiffusionPipeline.generate_pieces``:
    hard labels for a given emotion (exactly the training-time condition), soft weights otherwise."""
    if cond is None:
        return None
    if request.mode == "given":
        return EMOTIONS.index(request.emotion), cond[1][start:stop]
    return cond[0][start:stop], cond[1][start:stop]
