"""The voice carries the emotion: pitch, loudness, rate and contours differ as designed."""

from __future__ import annotations

import numpy as np
import pytest

from emodiffusion.audio.loading import resample
from emodiffusion.data.synth import features, prosody
from emodiffusion.data.synth.espeak import synthesize
from emodiffusion.data.synth.sentences import Phrase, phrase_at


def _speak(emotion, intensity=1.0, language="en", index=123):
    style = prosody.style_at(emotion, intensity)
    rng = np.random.default_rng(0)
    phrase = phrase_at(language, index)
    syn = synthesize(prosody.phrase_ssml(phrase, style, rng), voice=prosody.voice_name(language, "m3"), ssml=True,
                     **prosody.espeak_parameters(style, language))
    audio = resample(syn.samples.astype(np.float32) / 32768, syn.sample_rate, 16000)
    n = int(len(audio) / 640)
    f0 = features.pitch_hz(audio, n, 25)
    loud = features.loudness_db(audio, n, 25)
    return {"f0": float(np.median(f0[f0 > 0])), "f0_spread": float(np.percentile(f0[f0 > 0], 90) - np.percentile(f0[f0 > 0], 10)),
            "loud": float(np.percentile(loud, 90)), "seconds": len(audio) / 16000}


@pytest.fixture(scope="module")
def voices():
    return {e: _speak(e) for e in ("neutral", "angry", "sad", "surprised", "serious")}


def test_pitch_level_follows_the_emotion(voices):
    assert voices["surprised"]["f0"] > 1.15 * voices["neutral"]["f0"] > 1.15 * voices["sad"]["f0"]
    assert voices["serious"]["f0"] < voices["neutral"]["f0"]


def test_loudness_rate_and_range_follow_the_emotion(voices):
    assert voices["angry"]["loud"] > voices["sad"]["loud"] + 5.0
    assert voices["sad"]["seconds"] > 1.15 * voices["angry"]["seconds"]
    assert voices["surprised"]["f0_spread"] > 2 * voices["sad"]["f0_spread"]


def test_intensity_scales_the_voice():
    full, half = _speak("angry", 1.0), _speak("angry", 0.5)
    calm = _speak("angry", 0.0)
    assert full["loud"] > half["loud"] + 1.0 > calm["loud"] + 2.0
    assert full["f0_spread"] > 1.5 * half["f0_spread"] and full["f0"] > half["f0"] > calm["f0"]


def test_contours_have_their_shapes():
    rng = np.random.default_rng(0)
    rise = prosody.contour_offsets(prosody.style_at("doubtful", 1.0), 8, rng)
    assert rise[-1] > rise[0] + 20 and np.argmax(rise) == 7
    fall = prosody.contour_offsets(prosody.style_at("sad", 1.0), 8, rng)
    assert fall[0] > fall[-1] and np.all(np.diff(fall) <= 0)
    peak = prosody.contour_offsets(prosody.style_at("surprised", 1.0), 8, rng)
    assert np.argmax(peak) == 0


def test_ssml_marks_every_word_and_escapes_text():
    phrase = phrase_at("en", 5)
    ssml = prosody.phrase_ssml(phrase, prosody.style_at("angry", 1.0), np.random.default_rng(0))
    assert ssml.startswith("<speak>") and ssml.count("<prosody") == len(phrase.words)
    assert phrase.words[1] in ssml and ssml.removesuffix("</speak>").endswith(".</prosody>")
    odd = Phrase("en", ("Tom", "&", "<Jerry>"))
    assert "&amp;" in prosody.phrase_ssml(odd, prosody.FLAT, np.random.default_rng(0))
    assert "&lt;Jerry&gt;." in prosody.phrase_ssml(odd, prosody.FLAT, np.random.default_rng(0))


def test_tremolo_modulates_the_scared_voice():
    audio = np.ones(22050, np.float32)
    out = prosody.apply_tremolo(audio, 0.3, 22050, np.random.default_rng(0))
    assert out.min() == pytest.approx(0.7, abs=0.01) and out.max() == pytest.approx(1.0, abs=0.01)
    assert prosody.apply_tremolo(audio, 0.0, 22050, np.random.default_rng(0)) is audio
