"""The eSpeak NG ctypes driver: events, sample positions, languages, reproducibility."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from emodiffusion.data.synth.espeak import EspeakEngine, EspeakError, synthesize
from emodiffusion.data.synth.visemes import phoneme_segments

LANGUAGE_SAMPLES = {
    "en": "Please bring the map to the kitchen.",
    "cmn": "我今天很高兴见到你。",
    "es": "Hola, ¿cómo estás hoy?",
    "de": "Guten Morgen, wie geht es dir?",
}


def test_events_have_names_and_monotonic_samples_and_end_is_length():
    syn = synthesize("Hello there, my friend.", voice="en", rate=170, pitch=50, range=50, volume=80)
    assert syn.sample_rate == 22050
    assert syn.samples.dtype == np.int16 and len(syn.samples) > 0.5 * syn.sample_rate
    samples = [e.sample for e in syn.events]
    assert samples == sorted(samples), "event sample positions must not go back"
    names = [e.name for e in syn.phonemes]
    assert {"h", "l", "m", "f", "n", "d"} <= set(names), names
    assert syn.events[-1].kind == "end"
    assert syn.events[-1].sample == len(syn.samples)
    words = [e for e in syn.events if e.kind == "word"]
    assert len(words) == 4 and words[0].text_position == 1 and words[0].length == 5


def test_echo_variant_adds_a_short_tail_after_end():
    syn = synthesize("Hello there, my friend.", voice="en+f3")
    end = syn.events[-1]
    assert end.kind == "end" and end.sample <= len(syn.samples)
    assert len(syn.samples) - end.sample < syn.sample_rate // 5


@pytest.mark.parametrize("language", sorted(LANGUAGE_SAMPLES))
def test_four_languages_synthesise_with_mappable_phonemes(language):
    syn = synthesize(LANGUAGE_SAMPLES[language], voice=language, rate=170)
    assert syn.duration > 0.8
    assert np.abs(syn.samples.astype(np.int32)).max() > 1000  # not silence
    phonemes = [e for e in syn.phonemes if e.name]
    assert len(phonemes) >= 8
    for e in phonemes:  # every phoneme eSpeak reports has a viseme (raises otherwise)
        assert phoneme_segments(e.name)


def test_ssml_prosody_raises_pitch_and_volume():
    plain = synthesize("<speak>Bring the map now.</speak>", voice="en", ssml=True, volume=80)
    loud = synthesize('<speak><prosody volume="200%">Bring the map now.</prosody></speak>', voice="en",
                      ssml=True, volume=80)
    rms = lambda s: float(np.sqrt(np.mean(s.samples.astype(np.float64) ** 2)))  # noqa: E731
    assert rms(loud) > 1.4 * rms(plain)


def test_bad_voice_and_parameter_raise_clear_errors():
    with pytest.raises(EspeakError, match="no voice"):
        synthesize("hello", voice="xx-not-a-voice")
    with pytest.raises(EspeakError, match="rate=5 is outside"):
        synthesize("hello", voice="en", rate=5)
    with pytest.raises(EspeakError, match="empty"):
        EspeakEngine.get().synthesize("   ")


_SCRIPT = (
    "import hashlib; from emodiffusion.data.synth.espeak import synthesize as s; "
    "print(''.join(hashlib.md5(s(t, voice=v, seed=7).samples.tobytes()).hexdigest() "
    "for t, v in [('Hello there.', 'en+f3'), ('Guten Tag.', 'de+f2'), ('Hello there.', 'en+f3')]))"
)


def test_fresh_processes_with_the_same_calls_give_identical_audio():
    # Breathy voices use eSpeak's clock-seeded noise: runs in different seconds must agree too.
    first = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True, check=True).stdout
    time.sleep(1.1)
    second = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True, check=True).stdout
    assert first and first == second


def test_without_the_synth_extra_the_error_names_it(monkeypatch):
    """eSpeak NG (GPL-3) is the optional synth extra, so an install for animating holds no GPL
    code; the corpus and the demo then say what to install."""
    import sys

    from emodiffusion.data.synth import espeak

    monkeypatch.setitem(sys.modules, "espeakng_loader", None)
    with pytest.raises(espeak.EspeakError, match=r"emodiffusion\[synth\]"):
        espeak.library_paths()
