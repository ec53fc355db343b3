"""The speech engines of the synthetic corpus and their voices: eSpeak NG (every language,
no apt step), Festival and flite (US English, Debian packages).

Each voice is a training voice or a held-out one (test split only); docs/performer.md lists
them. ``available`` tells which engines and voices this machine has, with a one-line install
hint for each missing one, so generation never fails on a missing engine it was not asked for.
``speak_english`` turns one phrase and an emotional style into audio and IPA-named phones for
the Festival and flite voices (eSpeak keeps its own richer path in ``clip.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from emodiffusion.audio import voice_shift
from emodiffusion.data.synth import festival, flite, prosody
from emodiffusion.data.synth.arpabet import phone_ipa

ENGINES = ("espeak", "festival", "flite")
# Engines that only speak English (their voices are US / Scottish English).
ENGLISH_ONLY = ("festival", "flite")


@dataclass(frozen=True)
class VoiceEntry:
    engine: str
    name: str
    held_out: bool = False  # appears only in the test split


VOICES: tuple[VoiceEntry, ...] = (
    *(VoiceEntry("espeak", v) for v in prosody.TRAIN_VARIANTS),
    *(VoiceEntry("espeak", v, True) for v in prosody.TEST_VARIANTS),
    VoiceEntry("festival", "kal_diphone"), VoiceEntry("festival", "cmu_us_slt_arctic_hts"),
    VoiceEntry("festival", "ked_diphone", True),
    VoiceEntry("flite", "slt"), VoiceEntry("flite", "kal16"), VoiceEntry("flite", "rms"),
    VoiceEntry("flite", "awb", True),
)
# The apt package that holds each non-eSpeak voice (for the install hints).
PACKAGES = {("festival", "kal_diphone"): "festvox-kallpc16k", ("festival", "ked_diphone"): "festvox-kdlpc16k",
            ("festival", "cmu_us_slt_arctic_hts"): "festvox-us-slt-hts"}
FESTIVAL_PACKAGES = ("festival", "festvox-kallpc16k", "festvox-kdlpc16k", "festvox-us-slt-hts")
FLITE_PACKAGES = ("flite",)
EDGE_PAUSE_S = 0.1  # leading / trailing pause an engine phrase keeps (the clip adds its own)


def voices_of(engine: str, *, held_out: bool | None = None) -> tuple[str, ...]:
    return tuple(v.name for v in VOICES if v.engine == engine and (held_out is None or v.held_out == held_out))


def parse_engines(text: str) -> tuple[str, ...]:
    """``espeak,festival`` -> ('espeak', 'festival'), refusing unknown or repeated names."""
    names = tuple(x.strip() for x in text.split(",") if x.strip())
    unknown = [n for n in names if n not in ENGINES]
    if unknown or not names:
        raise ValueError(f"--engines: unknown {', '.join(unknown) or '(none given)'}; known: {', '.join(ENGINES)}")
    if len(set(names)) != len(names):
        raise ValueError(f"--engines lists an engine twice: {', '.join(names)}")
    return names


def available(engines: tuple[str, ...] = ENGINES) -> tuple[dict[str, tuple[str, ...]], list[str]]:
    """({engine: voices installed, in VOICES order}, messages naming what is missing and how to install it).

    An engine with none of its voices installed is left out of the dict.
    """
    found, missing = {}, []
    for engine in engines:
        if engine == "espeak":  # a Python dependency (espeakng-loader): always there
            found[engine] = voices_of("espeak")
            continue
        module = festival if engine == "festival" else flite
        if module.executable() is None:
            missing.append(f"{engine} is not installed: skipping its voices ({module.INSTALL_HINT}, or make install-dev as root)")
            continue
        have = set(module.installed_voices())
        if engine == "festival" and not voice_shift.have_pyworld():  # the HTS voice's pitch needs it
            for v in festival.HTS_VOICES:
                if v in have:
                    missing.append(f"festival voice {v} needs pyworld for its pitch: skipping it ({voice_shift.INSTALL_HINT})")
                    have.discard(v)
        voices = tuple(v for v in voices_of(engine) if v in have)
        for v in voices_of(engine):
            if v not in have and not any(m.startswith(f"{engine} voice {v} ") for m in missing):
                missing.append(f"{engine} voice {v} is not installed: skipping it "
                               f"(apt-get install {PACKAGES.get((engine, v), engine)})")
        if voices:
            found[engine] = voices
    return found, missing


def prosody_controls(style: prosody.VoiceStyle) -> dict[str, float]:
    """The emotion's rate, pitch level and pitch range as engine-neutral controls.

    ``stretch``: duration factor (the FLAT voice's rate / the style's rate); ``semitones``: the
    pitch level (0.15 semitone per eSpeak pitch unit above the FLAT voice's); ``range_scale``:
    the pitch range relative to the FLAT voice's; ``gain``: the volume relative to FLAT's.
    """
    flat = prosody.FLAT
    return {"stretch": flat.rate / style.rate, "semitones": 0.15 * (style.pitch - flat.pitch),
            "range_scale": max(style.range, 5.0) / flat.range, "gain": style.volume / flat.volume}


# Active-speech RMS the engines' phrases are brought to before the emotion's gain (dB re full
# scale): eSpeak's level at the FLAT volume after clip.AUDIO_GAIN (about -28 dB, measured over 60 clips), so the performer's
# loudness-driven jaw reads every engine alike.
SPEECH_RMS_DB = -28.0


def _trim_edges(samples: np.ndarray, sr: int, phones: list[tuple[str, float, float]]):
    """Shorten a leading / trailing pause to EDGE_PAUSE_S (samples and phone times together)."""
    start = 0
    if phones and phones[0][0] == "" and phones[0][2] > EDGE_PAUSE_S:
        start = int(round((phones[0][2] - EDGE_PAUSE_S) * sr))
    end = len(samples)
    if phones and phones[-1][0] == "" and phones[-1][2] - phones[-1][1] > EDGE_PAUSE_S:
        end = int(round((phones[-1][1] + EDGE_PAUSE_S) * sr))
    shift = start / sr
    duration = (end - start) / sr
    out = [(n, max(a - shift, 0.0), min(b - shift, duration)) for n, a, b in phones]
    out = [p for p in out if p[2] > p[1]]
    out[-1] = (out[-1][0], out[-1][1], duration)
    return samples[start:end], out


def speak_english(engine: str, voice: str, text: str, style: prosody.VoiceStyle) -> tuple[np.ndarray, int, list]:
    """(float32 samples, sample rate, [(IPA name, start s, end s)]) of ``text`` by a Festival or flite voice."""
    controls = prosody_controls(style)
    module = {"festival": festival, "flite": flite}.get(engine)
    if module is None:
        raise ValueError(f"engine {engine!r} is not a Festival / flite engine ({', '.join(ENGLISH_ONLY)})")
    spoken = module.synthesize(text, voice, stretch=controls["stretch"], semitones=controls["semitones"],
                               range_scale=controls["range_scale"])
    phones = [(phone_ipa(engine, n), a, b) for n, a, b in spoken.phones]  # raises on an unknown phone
    samples, phones = _trim_edges(spoken.samples, spoken.sample_rate, phones)
    speech = np.zeros(len(samples), bool)
    for n, a, b in phones:
        if n:
            speech[int(a * spoken.sample_rate):int(b * spoken.sample_rate)] = True
    active = samples[speech] if speech.any() else samples
    rms = float(np.sqrt(np.mean(np.square(active, dtype=np.float64)))) if active.size else 0.0
    if rms <= 0:
        raise ValueError(f"{engine} voice {voice} produced silence for {text[:40]!r}")
    gain = 10 ** (SPEECH_RMS_DB / 20) / rms * controls["gain"]
    return (samples * gain).astype(np.float32), spoken.sample_rate, phones
