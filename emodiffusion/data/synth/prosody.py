"""Voices and the emotional prosody of the nine emotions.

The voice carries the emotion through eSpeak's global parameters (pitch level, pitch range,
rate, volume, word gap), a per-emotion pitch contour over each phrase (SSML ``prosody`` per
word, which eSpeak NG 1.52 honours), accents on some words, pauses, and one post-processing
effect (a tremolo for scared). Intensity interpolates every setting between a flat, calm voice
(intensity 0) and the emotion's full setting (intensity 1).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from xml.sax.saxutils import escape

import numpy as np

from emodiffusion.emotions import EMOTIONS, normalize_emotion
from emodiffusion.data.synth.sentences import LANGUAGES, WORD_JOINER, Phrase

# eSpeak voice of each language and the variants (timbres) used. Held-out variants appear only
# in the test split, so the test measures generalisation to unseen voices.
BASE_VOICE = {"en": "en", "cmn": "cmn", "es": "es", "de": "de"}
# eSpeak speaks Mandarin syllables slowly at a given words-per-minute rate: speed it up.
RATE_FACTOR = {"en": 1.0, "cmn": 1.3, "es": 1.0, "de": 1.0}
TRAIN_VARIANTS = ("m1", "m3", "m2", "f2", "f3", "f1")
TEST_VARIANTS = ("m7", "f4")
INTENSITIES = (0.5, 1.0)


def voice_name(language: str, variant: str) -> str:
    if language not in BASE_VOICE:
        raise ValueError(f"no eSpeak voice for language {language!r}; known: {', '.join(BASE_VOICE)}")
    return f"{BASE_VOICE[language]}+{variant}"


@dataclass(frozen=True)
class VoiceStyle:
    """How an emotion sounds at full intensity (eSpeak units, see espeak.PARAMETER_RANGES)."""

    pitch: float          # base pitch 0..100
    range: float          # pitch range 0..100
    rate: float           # words per minute
    volume: float         # 0..200
    wordgap: float        # extra gap between words, 10 ms units
    pause_ms: float       # pause between phrases
    contour: str          # pitch shape over a phrase, see CONTOURS
    contour_depth: float  # percent pitch change the contour spans
    accent_prob: float    # chance that a word carries a pitch/volume accent
    accent_pitch: float   # percent pitch raise on an accented word
    accent_volume: float  # percent volume raise on an accented word
    hesitation_prob: float  # chance of a short break after a word
    tremolo: float = 0.0  # depth of a 7 Hz amplitude tremolo (post-processing)


# Intensity 0: a flat, calm voice every emotion starts from.
FLAT = VoiceStyle(pitch=48, range=35, rate=165, volume=72, wordgap=0, pause_ms=250, contour="declination",
                  contour_depth=6, accent_prob=0.05, accent_pitch=5, accent_volume=0, hesitation_prob=0.0)

STYLES: dict[str, VoiceStyle] = {
    "neutral": VoiceStyle(50, 50, 170, 75, 0, 250, "declination", 10, 0.15, 12, 5, 0.0),
    "angry": VoiceStyle(56, 70, 190, 112, 1, 150, "fall", 25, 0.45, 25, 25, 0.0),
    "doubtful": VoiceStyle(47, 60, 150, 65, 2, 350, "rise", 40, 0.15, 10, 0, 0.25),
    "surprised": VoiceStyle(76, 90, 180, 98, 0, 250, "peak_start", 40, 0.3, 30, 15, 0.0),
    "happy": VoiceStyle(66, 85, 185, 90, 0, 200, "arch", 25, 0.35, 25, 10, 0.0),
    "sad": VoiceStyle(34, 15, 140, 50, 3, 500, "fall", 12, 0.05, 5, 0, 0.2),
    "scared": VoiceStyle(72, 40, 210, 68, 0, 200, "jitter", 20, 0.2, 15, 5, 0.25, tremolo=0.3),
    "serious": VoiceStyle(38, 25, 150, 88, 1, 400, "declination", 12, 0.2, 10, 15, 0.05),
    "proud": VoiceStyle(42, 65, 145, 100, 1, 350, "arch", 20, 0.3, 18, 15, 0.05),
}
assert set(STYLES) == set(EMOTIONS)

CONTOURS = ("declination", "fall", "rise", "peak_start", "arch", "jitter")


def style_at(emotion: str, intensity: float) -> VoiceStyle:
    """The emotion's style scaled to ``intensity`` (0 = FLAT, 1 = full)."""
    emotion = normalize_emotion(emotion, where="voice style")
    if not 0.0 <= intensity <= 1.0:
        raise ValueError(f"intensity {intensity} outside 0..1")
    full = STYLES[emotion]
    values = {}
    for f in fields(VoiceStyle):
        a, b = getattr(FLAT, f.name), getattr(full, f.name)
        values[f.name] = b if isinstance(b, str) else a + intensity * (b - a)
    return VoiceStyle(**values)


def contour_offsets(style: VoiceStyle, n_words: int, rng: np.random.Generator) -> np.ndarray:
    """Percent pitch offset of each word of a phrase (before accents)."""
    x = np.linspace(0.0, 1.0, n_words) if n_words > 1 else np.zeros(1)
    d = style.contour_depth
    if style.contour == "declination":
        shape = 0.5 - x
    elif style.contour == "fall":
        shape = 0.3 - x ** 1.5
    elif style.contour == "rise":
        shape = np.where(x > 0.7, (x - 0.7) / 0.3, 0.0) - 0.15
    elif style.contour == "peak_start":
        shape = np.exp(-4.0 * x) - 0.3
    elif style.contour == "arch":
        shape = np.sin(np.pi * x) - 0.3
    elif style.contour == "jitter":
        shape = rng.uniform(-0.5, 0.5, n_words) + 0.3 * x
    else:
        raise ValueError(f"unknown contour {style.contour!r}; known: {', '.join(CONTOURS)}")
    return d * shape


def espeak_parameters(style: VoiceStyle, language: str = "en") -> dict[str, int]:
    """The global eSpeak parameters of a style (rounded and kept inside eSpeak's ranges)."""
    return {
        "pitch": int(round(np.clip(style.pitch, 0, 100))),
        "range": int(round(np.clip(style.range, 0, 100))),
        "rate": int(round(np.clip(style.rate * RATE_FACTOR.get(language, 1.0), 80, 450))),
        "volume": int(round(np.clip(style.volume, 0, 200))),
        "wordgap": int(round(np.clip(style.wordgap, 0, 100))),
    }


def phrase_ssml(phrase: Phrase, style: VoiceStyle, rng: np.random.Generator) -> str:
    """SSML for one phrase: each word in its own ``prosody`` with the contour and accents."""
    if phrase.language not in LANGUAGES:
        raise ValueError(f"unknown language {phrase.language!r}")
    words = list(phrase.words)
    offsets = contour_offsets(style, len(words), rng)
    accents = rng.random(len(words)) < style.accent_prob
    hesitations = rng.random(len(words)) < style.hesitation_prob
    hesitations[-1] = False
    shown = phrase.shown_words
    parts = []
    for i, text in enumerate(shown):
        pitch = offsets[i] + (style.accent_pitch if accents[i] else 0.0)
        volume = 100.0 + (style.accent_volume if accents[i] else 0.0)
        parts.append(f'<prosody pitch="{pitch:+.0f}%" volume="{volume:.0f}%">{escape(text)}</prosody>')
        if hesitations[i]:
            parts.append(f'<break time="{int(rng.uniform(150, 350))}ms"/>')
    return "<speak>" + WORD_JOINER[phrase.language].join(parts) + "</speak>"


def apply_tremolo(audio: np.ndarray, depth: float, sample_rate: int, rng: np.random.Generator) -> np.ndarray:
    """Amplitude tremolo around 7 Hz (a trembling voice); depth 0 returns the input."""
    if depth <= 0:
        return audio
    t = np.arange(len(audio)) / sample_rate
    freq = rng.uniform(6.0, 8.0)
    gain = 1.0 - depth * 0.5 * (1.0 + np.sin(2 * np.pi * freq * t + rng.uniform(0, 2 * np.pi)))
    return (audio * gain).astype(np.float32)
