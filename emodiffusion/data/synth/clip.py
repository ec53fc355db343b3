"""One synthetic clip: phrases spoken with an emotional voice, then performed.

The clip is silence, phrase, pause, phrase, ..., silence at the engine's rate (eSpeak 22050 Hz,
Festival and flite 16 kHz), resampled once to 16 kHz. Phrases are added while that brings the clip closer to the target duration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from emodiffusion.audio.loading import SAMPLE_RATE, resample
from emodiffusion.data.corpus import FPS, frames_for_duration
from emodiffusion.data.synth import engines, prosody
from emodiffusion.data.synth.espeak import EspeakEngine
from emodiffusion.data.synth.performer import EmotionSegment, perform
from emodiffusion.data.synth.sentences import Phrase, split_phrase

AUDIO_GAIN = 0.5  # eSpeak's int16 full scale -> 0.5: headroom for resampling, levels kept


@dataclass(frozen=True)
class ClipSpec:
    """Everything needed to render one clip (planned in the parent, rendered in a worker)."""

    clip_id: str
    split: str
    language: str
    variant: str                      # the engine's voice: eSpeak variant (m3), Festival / flite voice name
    emotion: str                      # the emotion the clip ends in (its label)
    intensity: float
    phrases: tuple[Phrase, ...]       # candidates, used in order while the clip is short
    target_duration: float
    seed: int
    first_emotion: str | None = None  # set for clips whose emotion changes after phrase 1
    first_intensity: float | None = None
    engine: str = "espeak"            # engines.ENGINES

    @property
    def voice(self) -> str:
        """The engine's name for the voice (eSpeak: language+variant)."""
        return prosody.voice_name(self.language, self.variant) if self.engine == "espeak" else self.variant

    @property
    def speaker(self) -> str:
        """The corpus's speaker field: eSpeak's voice name as before, else engine:voice."""
        return self.voice if self.engine == "espeak" else f"{self.engine}:{self.variant}"


@dataclass
class RenderedClip:
    audio: np.ndarray                 # 16 kHz float32 mono
    blendshapes: np.ndarray           # [frames, 51]
    text: str
    phones: list[tuple[str, float, float]]
    schedule: list[EmotionSegment]
    phrases_used: int


def _phone_intervals(events, offset_s: float, sr: int) -> list[tuple[str, float, float]]:
    """Phoneme events of one synthesis -> (name, start s, end s); each ends where the next
    event (phoneme or the final END) begins."""
    marks = [e for e in events if e.kind in ("phoneme", "end")]
    out = []
    for a, b in zip(marks, marks[1:]):
        if a.kind == "phoneme" and b.sample > a.sample:
            out.append((a.name, offset_s + a.sample / sr, offset_s + b.sample / sr))
    return out


def render_clip(spec: ClipSpec, engine: EspeakEngine | None = None) -> RenderedClip:
    """Speak and perform ``spec``. The same spec in the same call order gives the same clip."""
    if spec.engine not in engines.ENGINES:
        raise ValueError(f"clip {spec.clip_id}: unknown engine {spec.engine!r}; known: {', '.join(engines.ENGINES)}")
    if spec.engine != "espeak" and spec.language != "en":
        raise ValueError(f"clip {spec.clip_id}: {spec.engine} speaks only en, not {spec.language!r}")
    espeak = spec.engine == "espeak"
    if espeak:
        engine = engine or EspeakEngine.get()
    rng = np.random.default_rng(spec.seed)
    sr = engine.sample_rate if espeak else 16000  # Festival (resampled inside it) and flite give 16 kHz
    changes = spec.first_emotion is not None
    if not spec.phrases:
        raise ValueError(f"clip {spec.clip_id}: no phrases to speak")
    phrases = list(spec.phrases)
    if changes:  # the emotion changes in the middle of the first phrase
        phrases[:1] = split_phrase(phrases[0])
    min_phrases = 2 if changes else 1

    pieces = [np.zeros(int(rng.uniform(0.15, 0.35) * sr), np.float32)]
    cursor = len(pieces[0])
    phones: list[tuple[str, float, float]] = [("", 0.0, cursor / sr)]
    change_s = None
    spoken: list[Phrase] = []
    phrase_lengths: list[float] = []
    for i, phrase in enumerate(phrases):
        if i >= min_phrases:
            now = cursor / sr
            mean_len = float(np.mean(phrase_lengths))
            if abs(now + 0.3 + mean_len - spec.target_duration) >= abs(now - spec.target_duration):
                break
        first_part = changes and i == 0
        emotion = spec.first_emotion if first_part else spec.emotion
        intensity = spec.first_intensity if first_part else spec.intensity
        style = prosody.style_at(emotion, intensity)
        if i > 0:
            pause = np.zeros(int(style.pause_ms / 1000 * rng.uniform(0.8, 1.2) * sr), np.float32)
            phones.append(("", cursor / sr, (cursor + len(pause)) / sr))
            if changes and i == 1:
                change_s = (cursor + len(pause) / 2) / sr
            pieces.append(pause)
            cursor += len(pause)
        if espeak:
            ssml = prosody.phrase_ssml(phrase, style, rng)
            syn = engine.synthesize(ssml, voice=spec.voice, ssml=True, seed=int(rng.integers(2 ** 31)),
                                    **prosody.espeak_parameters(style, spec.language))
            audio = syn.samples.astype(np.float32) * (AUDIO_GAIN / 32768.0)
            ph = _phone_intervals(syn.events, cursor / sr, sr)
        else:  # rate, pitch level and range only: no per-word contour or accents (docs/performer.md)
            audio, engine_sr, local = engines.speak_english(spec.engine, spec.voice, phrase.text, style)
            if engine_sr != sr:
                raise ValueError(f"clip {spec.clip_id}: {spec.engine} gave {engine_sr} Hz, expected {sr} Hz")
            ph = [(n, cursor / sr + a, cursor / sr + b) for n, a, b in local]
        audio = prosody.apply_tremolo(audio, style.tremolo, sr, rng)
        end_s = (cursor + len(audio)) / sr
        if ph and ph[-1][2] < end_s:  # eSpeak's echo tail after END is silence for the face
            phones.append(("", ph[-1][2], end_s))
        phones.extend(ph)
        pieces.append(audio)
        cursor += len(audio)
        spoken.append(phrase)
        phrase_lengths.append(len(audio) / sr)
    tail = np.zeros(int(rng.uniform(0.2, 0.4) * sr), np.float32)
    phones.append(("", cursor / sr, (cursor + len(tail)) / sr))
    pieces.append(tail)
    phones.sort(key=lambda p: p[1])

    audio16 = resample(np.concatenate(pieces), sr, SAMPLE_RATE)
    peak = float(np.abs(audio16).max())
    if peak > 1.0:
        raise ValueError(f"clip {spec.clip_id}: audio peak {peak:.3f} over full scale (lower AUDIO_GAIN)")
    n = frames_for_duration(len(audio16) / SAMPLE_RATE, FPS)
    if changes:
        cf = int(np.clip(round(change_s * FPS), 1, n - 1))
        schedule = [EmotionSegment(0, cf, spec.first_emotion, spec.first_intensity),
                    EmotionSegment(cf, n, spec.emotion, spec.intensity)]
    else:
        schedule = [EmotionSegment(0, n, spec.emotion, spec.intensity)]
    face = perform(phones, audio16, schedule, np.random.default_rng([spec.seed, 1]))
    text = ("" if spec.language == "cmn" else " ").join(p.text for p in spoken)
    return RenderedClip(audio16, face, text, phones, schedule, len(spoken))
