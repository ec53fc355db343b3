"""The performer: mouth follows the phonemes, emotions show in the upper face, random motion."""

from __future__ import annotations

import numpy as np
import pytest

from emodiffusion.audio.loading import resample
from emodiffusion.blendshapes import channel_index
from emodiffusion.data.synth import face_stats, upper_face
from emodiffusion.data.synth.clip import _phone_intervals
from emodiffusion.data.synth.espeak import synthesize
from emodiffusion.data.synth.performer import EmotionSegment, emotion_strength, perform
from emodiffusion.data.synth.visemes import UnknownPhonemeError, phoneme_segments

J, CLOSE = channel_index("jawOpen"), channel_index("mouthClose")
PRESS = [channel_index("mouthPressLeft"), channel_index("mouthPressRight")]
MOUTH_CHANNELS = [J, CLOSE, channel_index("mouthFunnel"), channel_index("mouthPucker")] + PRESS


def _speak(text="Bob and Pam saw a map.", lead=0.5):
    syn = synthesize(text, voice="en", rate=150, pitch=50, range=50, volume=80)
    pad = np.zeros(int(lead * syn.sample_rate), np.float32)
    audio22 = np.concatenate([pad, syn.samples.astype(np.float32) * (0.5 / 32768), pad])
    phones = [("", 0.0, lead)] + _phone_intervals(syn.events, lead, syn.sample_rate)
    end = len(audio22) / syn.sample_rate
    phones.append(("", phones[-1][2], end))
    return resample(audio22, syn.sample_rate, 16000), phones


def _frames_inside(phones, kinds, fps=25):
    """Frames whose time lies in the middle 60% of a phone whose first viseme is in ``kinds``."""
    out = []
    for name, start, end in phones:
        if phoneme_segments(name)[0][0] in kinds:
            a, b = start + 0.2 * (end - start), end - 0.2 * (end - start)
            out += [k for k in range(int(np.ceil(a * fps)), int(np.floor(b * fps)) + 1)]
    return out


def _neutral(n):
    return [EmotionSegment(0, n, "neutral", 1.0)]


def test_jaw_opens_in_vowels_and_closes_in_silence_and_bilabials():
    audio, phones = _speak()
    n = int(round(len(audio) / 16000 * 25))
    face = perform(phones, audio, _neutral(n), np.random.default_rng(0))
    vowels = _frames_inside(phones, {"AA", "EH", "AH", "OW"})
    bilabial = [k for name, s, e in phones if phoneme_segments(name)[0][0] == "PBM"
                for k in [int(round((s + e) / 2 * 25))]]
    silence = list(range(0, 8))  # the first 0.32 s lie in the 0.5 s lead silence
    assert len(vowels) >= 5 and len(bilabial) >= 4
    assert face[vowels, J].mean() > 0.18  # about 0.21-0.23: eSpeak state carried across calls varies it a little
    assert face[silence, J].max() < 0.06
    assert face[bilabial, J].mean() < 0.6 * face[vowels, J].mean()
    assert face[bilabial, CLOSE].mean() > 0.12 and face[vowels, CLOSE].mean() < 0.5 * face[bilabial, CLOSE].mean()
    assert face[bilabial][:, PRESS].mean() > 0.1 and face[vowels][:, PRESS].mean() < 0.5 * face[bilabial][:, PRESS].mean()
    assert face.shape == (n, 51) and face.min() >= 0 and face.max() <= 1


def test_mouth_is_fixed_by_audio_upper_face_is_not():
    audio, phones = _speak()
    n = int(round(len(audio) / 16000 * 25))
    a = perform(phones, audio, _neutral(n), np.random.default_rng(1))
    b = perform(phones, audio, _neutral(n), np.random.default_rng(2))
    np.testing.assert_array_equal(a[:, MOUTH_CHANNELS], b[:, MOUTH_CHANNELS])
    assert np.abs(a[:, face_stats.UPPER_IDX] - b[:, face_stats.UPPER_IDX]).max() > 0.05  # blinks, gaze


def test_louder_speech_opens_the_jaw_wider():
    audio, phones = _speak()
    n = int(round(len(audio) / 16000 * 25))
    quiet = perform(phones, audio * 0.3, _neutral(n), np.random.default_rng(0))
    loud = perform(phones, audio * 1.8, _neutral(n), np.random.default_rng(0))
    assert loud[:, J].mean() > 1.2 * quiet[:, J].mean()


def _upper(emotion, intensity=1.0, n=250, f0=None, seed=0):
    strength = emotion_strength([EmotionSegment(0, n, emotion, intensity)], n)
    f0 = np.zeros(n) if f0 is None else f0
    return upper_face.upper_face(strength=strength, emotions=tuple(upper_face.EXPRESSIONS), f0=f0,
                                 loudness=np.full(n, -20.0), fps=25, rng=np.random.default_rng(seed))


def _mean(face, *names):
    return float(np.mean([face[:, channel_index(n)].mean() for n in names]))


def test_emotions_show_their_described_expressions():
    neutral = _upper("neutral")
    assert _mean(_upper("angry"), "browDownLeft", "browDownRight") > _mean(neutral, "browDownLeft") + 0.1
    assert _mean(_upper("angry"), "eyeSquintLeft") > _mean(neutral, "eyeSquintLeft") + 0.2
    surprised = _upper("surprised")
    assert _mean(surprised, "eyeWideLeft", "eyeWideRight") > 0.3 and _mean(surprised, "browOuterUpLeft") > 0.3
    assert _mean(_upper("sad"), "browInnerUp") > _mean(neutral, "browInnerUp") + 0.15
    happy = _upper("happy")
    assert _mean(happy, "cheekSquintLeft") > 0.25 and _mean(happy, "mouthSmileLeft", "mouthSmileRight") > 0.3
    doubtful = _upper("doubtful")
    assert _mean(doubtful, "browOuterUpRight") - _mean(doubtful, "browOuterUpLeft") > 0.15
    scared = _upper("scared")
    assert _mean(scared, "eyeWideLeft") > 0.2 and _mean(scared, "browInnerUp") > 0.12
    assert _mean(_upper("serious"), "mouthPressLeft") > 0.15
    assert _mean(_upper("proud"), "mouthShrugLower") > 0.15


@pytest.mark.parametrize("emotion,channel", [("angry", "browDownLeft"), ("surprised", "eyeWideLeft"),
                                             ("sad", "browInnerUp"), ("happy", "cheekSquintLeft")])
def test_intensity_scales_the_expression(emotion, channel):
    full, half = _mean(_upper(emotion, 1.0), channel), _mean(_upper(emotion, 0.5), channel)
    assert full > 1.4 * half > 0


def test_brows_rise_on_pitch_accents():
    n = 100
    flat = np.full(n, 120.0)
    accented = flat.copy()
    accented[48:53] = [130, 150, 170, 150, 130]  # a pitch accent around frame 50
    assert upper_face.pitch_accents(accented, np.full(n, -20.0), 25) == [50]
    assert upper_face.pitch_accents(flat, np.full(n, -20.0), 25) == []
    raised = _upper("surprised", n=n, f0=accented)[:, channel_index("browInnerUp")]
    still = _upper("surprised", n=n, f0=flat)[:, channel_index("browInnerUp")]
    assert raised[50:58].mean() - still[50:58].mean() > 0.05
    np.testing.assert_allclose(raised[:45], still[:45])


def test_blinks_and_gaze_shifts_happen_at_random():
    a, b = _upper("neutral", n=1500, seed=1), _upper("neutral", n=1500, seed=2)  # 60 s each
    stats = face_stats.pool_stats([face_stats.clip_stats(a, 25)])
    assert 10 < stats["blink_rate"] < 35 and 0.08 < stats["blink_duration"] < 0.4
    assert stats["gaze_shift_rate"] > 10
    blink_frames = lambda f: {s for s, _, _ in face_stats.blinks(f, 25)}  # noqa: E731
    assert blink_frames(a) != blink_frames(b)


def test_emotion_change_crossfades_and_schedule_is_checked():
    sched = [EmotionSegment(0, 50, "happy", 1.0), EmotionSegment(50, 100, "sad", 0.5)]
    s = emotion_strength(sched, 100)
    happy, sad = 4, 5
    assert s[10, happy] == pytest.approx(1.0) and s[90, sad] == pytest.approx(0.5)
    assert 0.2 < s[50, happy] < 0.8 and 0.1 < s[50, sad] < 0.4
    with pytest.raises(ValueError, match="ends at frame 100 but the clip has 120"):
        emotion_strength(sched, 120)
    with pytest.raises(ValueError, match="expected it to start at 50"):
        emotion_strength([EmotionSegment(0, 50, "happy", 1.0), EmotionSegment(60, 100, "sad", 1.0)], 100)
    with pytest.raises(ValueError, match="unknown emotion"):
        emotion_strength([EmotionSegment(0, 100, "bored", 1.0)], 100)


def test_phoneme_names_from_espeak_map_to_visemes():
    assert phoneme_segments("") == [("sil", 1.0)]
    assert phoneme_segments("ˈaɪ") == [("AA", 0.5), ("IY", 0.5)]
    assert phoneme_segments("tʃ") == [("SH", 1.0)] and phoneme_segments("th") == [("TDN", 1.0)]
    assert [v for v, _ in phoneme_segments("ˈiou")] == ["IY", "OW", "UW"]
    assert phoneme_segments("s.") == [("SH", 1.0)]  # Mandarin retroflex
    assert phoneme_segments("ç") == [("S", 1.0)]
    with pytest.raises(UnknownPhonemeError, match="no viseme"):
        phoneme_segments("☃")
