"""The nine emotion categories of the paper's 3D-BEF data set, in one place."""

from __future__ import annotations

EMOTIONS: tuple[str, ...] = (
    "neutral", "angry", "doubtful", "surprised", "happy", "sad", "scared", "serious", "proud",
)
NUM_EMOTIONS = len(EMOTIONS)

# Arousal (activation) of each category, high (1) or not (0), after the circumplex of affect
# (Russell 1980: anger, fear, surprise and joy high; sadness low). The reader's arousal is the
# probability mass on the high ones.
HIGH_AROUSAL: tuple[str, ...] = ("angry", "surprised", "happy", "scared")

# Words real data sets and users use for the same categories.
ALIASES = {
    "fearful": "scared", "fear": "scared", "afraid": "scared",
    "anger": "angry", "mad": "angry",
    "happiness": "happy", "joy": "happy", "joyful": "happy",
    "sadness": "sad",
    "surprise": "surprised",
    "doubt": "doubtful", "contempt": "doubtful",
    "pride": "proud",
    "calm": "neutral",
}


def normalize_emotion(name: str | None, *, where: str = "") -> str | None:
    """Canonical emotion name for ``name`` (case-insensitive, aliases accepted); None stays None."""
    if name is None:
        return None
    key = name.strip().lower()
    if key in ("", "none", "null"):
        return None
    key = ALIASES.get(key, key)
    if key not in EMOTIONS:
        loc = f"{where}: " if where else ""
        raise ValueError(f"{loc}unknown emotion {name!r}; expected one of {', '.join(EMOTIONS)} (or none)")
    return key


def emotion_index(name: str) -> int:
    return EMOTIONS.index(normalize_emotion(name))
