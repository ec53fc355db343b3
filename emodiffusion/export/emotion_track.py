"""The emotion track in the ARKit JSON and npz files (docs/exports.md): writing and reading back.

JSON: ``"emotion": {"names": [9], "times": [N] s, "probabilities": [[9], ...], "intensity": [N]}``.
npz: arrays ``emotion_names`` [9], ``emotion_times`` [N], ``emotion_probabilities`` [N, 9],
``emotion_intensity`` [N]. Times are seconds (window centres), so the track does not depend on
the file's frame rate. Columns are matched by name on reading (any order, each emotion once).
"""

from __future__ import annotations

import numpy as np

from emodiffusion.animation import EmotionTrack
from emodiffusion.emotions import EMOTIONS

NPZ_KEYS = ("emotion_names", "emotion_times", "emotion_probabilities", "emotion_intensity")


class EmotionTrackError(ValueError):
    """An emotion track in a file that is malformed (the message names the file and field)."""


def to_json(track: EmotionTrack) -> dict:
    r = lambda a: (np.round(np.asarray(a, np.float64), 4) + 0.0).tolist()
    return {"names": list(EMOTIONS), "times": r(track.times), "probabilities": r(track.probabilities),
            "intensity": r(track.intensity)}


def to_npz(track: EmotionTrack) -> dict:
    return {"emotion_names": np.array(EMOTIONS), "emotion_times": track.times.astype(np.float32),
            "emotion_probabilities": track.probabilities.astype(np.float32),
            "emotion_intensity": track.intensity.astype(np.float32)}


def _build(names, times, probs, inten, where: str) -> EmotionTrack:
    names = [str(n).lower() for n in names]
    if sorted(names) != sorted(EMOTIONS):
        raise EmotionTrackError(f"{where}: names must be the nine emotions {', '.join(EMOTIONS)} once each, got {names}")
    try:
        times = np.asarray(times, np.float32)
        probs = np.asarray(probs, np.float32)
        inten = np.asarray(inten, np.float32)
    except (TypeError, ValueError) as exc:
        raise EmotionTrackError(f"{where}: non-numeric value ({exc})") from None
    n = len(times)
    if times.ndim != 1 or probs.shape != (n, len(EMOTIONS)) or inten.shape != (n,):
        raise EmotionTrackError(f"{where}: need times [N], probabilities [N, 9], intensity [N]; got "
                                f"{list(times.shape)}, {list(probs.shape)}, {list(inten.shape)}")
    if not (np.isfinite(probs).all() and np.isfinite(inten).all() and np.isfinite(times).all()):
        raise EmotionTrackError(f"{where}: non-finite value")
    order = [names.index(e) for e in EMOTIONS]
    return EmotionTrack(times, probs[:, order], inten)


def from_json(doc, where: str) -> EmotionTrack:
    if not isinstance(doc, dict):
        raise EmotionTrackError(f"{where}: expected an object with names, times, probabilities, intensity")
    missing = [k for k in ("names", "times", "probabilities", "intensity") if k not in doc]
    if missing:
        raise EmotionTrackError(f"{where}: missing field(s) {', '.join(missing)}")
    return _build(doc["names"], doc["times"], doc["probabilities"], doc["intensity"], where)


def from_npz(z, where: str) -> EmotionTrack | None:
    """The track of an open npz, None when it has none; refuses a partial one."""
    present = [k for k in NPZ_KEYS if k in z.files]
    if not present:
        return None
    if len(present) != len(NPZ_KEYS):
        raise EmotionTrackError(f"{where}: emotion track incomplete: has {', '.join(present)}, "
                                f"needs all of {', '.join(NPZ_KEYS)}")
    return _build(z["emotion_names"], z["emotion_times"], z["emotion_probabilities"], z["emotion_intensity"], where)
