"""Festival and flite voices of the synthetic corpus: phone timings from the engine, the phone ->
viseme mapping, emotional prosody, the manifest, held-out voices, determinism, the CLI."""

from __future__ import annotations

import collections
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from emodiffusion.cli import app
from emodiffusion.data.corpus import SPLITS, Corpus
from emodiffusion.data.synth import engines, festival, flite, prosody
from emodiffusion.data.synth.arpabet import ARPABET_IPA, phone_ipa
from emodiffusion.data.synth.features import pitch_hz
from emodiffusion.data.synth.generate import SynthConfig, generate_corpus, plan_corpus
from emodiffusion.data.synth.visemes import UnknownPhonemeError, phoneme_segments
from emodiffusion.data.validate import corpus_summary

TEXT = "Pay me now."
EXPECTED = ["p", "ey", "m", "iy", "n", "aw"]  # the CMU / radio phones of TEXT, in order
FOUND, _MISSING = engines.available(("festival", "flite"))
ENGINE_VOICES = [(e, v) for e in ("festival", "flite") for v in engines.voices_of(e)]


def _synth(engine, voice, **kw):
    if voice not in FOUND.get(engine, ()):
        why = [m for m in _MISSING if m.startswith((f"{engine} voice {voice} ", f"{engine} is not"))]
        pytest.skip(why[0] if why else f"{engine} voice {voice} not installed")
    return (festival if engine == "festival" else flite).synthesize(TEXT, voice, **kw)


def test_every_engine_phone_has_visemes_and_an_unknown_one_raises():
    for name, ipa in ARPABET_IPA.items():
        segs = phoneme_segments(ipa)
        assert segs and abs(sum(s for _, s in segs) - 1.0) < 1e-9, name
    assert phoneme_segments(phone_ipa("flite", "m")) == [("PBM", 1.0)]
    assert [v for v, _ in phoneme_segments(phone_ipa("festival", "ay"))] == ["AA", "IY"]
    assert phone_ipa("flite", "AH0") == phone_ipa("flite", "ah")  # stress digits ignored
    with pytest.raises(UnknownPhonemeError, match=r"festival phone 'qx'"):
        phone_ipa("festival", "qx")


@pytest.mark.parametrize("engine,voice", ENGINE_VOICES)
def test_engine_audio_length_matches_phone_timings_in_order(engine, voice):
    spoken = _synth(engine, voice)
    duration = len(spoken.samples) / spoken.sample_rate
    assert spoken.sample_rate == 16000 and duration > 0.5
    names = [n for n, _, _ in spoken.phones]
    assert [n for n in names if n not in ("pau", "h#")] == EXPECTED, names
    # The intervals tile the audio: from 0 to its last sample, each starting where the last ended.
    assert spoken.phones[0][1] == 0.0 and abs(spoken.phones[-1][2] - duration) < 1e-9
    assert all(abs(a[2] - b[1]) < 1e-9 and a[2] > a[1] for a, b in zip(spoken.phones, spoken.phones[1:]))
    # The timings are the audio's: the leading pause is quiet, the vowels are loud.
    def rms(a, b):
        seg = spoken.samples[int(a * 16000):int(b * 16000)]
        return float(np.sqrt(np.mean(seg.astype(np.float64) ** 2)) + 1e-9)
    vowels = [rms(a, b) for n, a, b in spoken.phones if n in ("ey", "iy", "aw")]
    assert 20 * np.log10(min(vowels) / rms(spoken.phones[0][1], spoken.phones[0][2] - 0.01)) > 20
    # Every phone maps to visemes (an unknown one would raise here).
    for n in names:
        phoneme_segments(phone_ipa(engine, n))


@pytest.mark.parametrize("engine,voice", ENGINE_VOICES)
def test_engine_prosody_follows_rate_and_pitch(engine, voice):
    base = _synth(engine, voice)
    slow = _synth(engine, voice, stretch=1.5)
    assert len(slow.samples) / len(base.samples) > 1.3
    if (engine, voice) == ("flite", "rms"):
        return  # rms's F0 model ignores the F0 targets (docs/performer.md)
    high = _synth(engine, voice, semitones=6.0)

    def median_f0(s):
        f0 = pitch_hz(s.samples, len(s.samples) // 640, 25.0)
        return float(np.median(f0[f0 > 0]))
    shift = 12 * np.log2(median_f0(high) / median_f0(base))
    assert 4.0 < shift < 8.0, shift


@pytest.mark.parametrize("engine,voice", ENGINE_VOICES)
def test_engine_is_deterministic(engine, voice):
    a, b = _synth(engine, voice, stretch=1.1, semitones=2.0), _synth(engine, voice, stretch=1.1, semitones=2.0)
    assert np.array_equal(a.samples, b.samples) and a.phones == b.phones


def test_unknown_engine_phone_raises_naming_engine_and_phone(monkeypatch):
    fake = festival.Spoken(np.ones(16000, np.float32) * 0.1, 16000, [("pau", 0.0, 0.2), ("zz", 0.2, 1.0)])
    monkeypatch.setattr(flite, "synthesize", lambda *a, **k: fake)
    with pytest.raises(UnknownPhonemeError, match=r"flite phone 'zz'"):
        engines.speak_english("flite", "slt", "hello", prosody.style_at("happy", 1.0))


def test_timings_that_miss_the_audio_are_refused():
    with pytest.raises(festival.FestivalError, match="segments end at 2.000 s but the audio lasts 1.000 s"):
        festival.segments_to_phones([("pau", 0.2), ("aa", 2.0)], 16000, 16000, "test")
    # a final pause cut short by the diphone synthesiser is accepted and ends with the audio
    phones = festival.segments_to_phones([("pau", 0.2), ("aa", 0.8), ("pau", 1.2)], 16000, 16000, "test")
    assert phones[-1] == ("pau", 0.8, 1.0)


def test_plan_gives_english_clips_to_each_engine_and_holds_voices_out():
    specs = plan_corpus(SynthConfig(clips=600, seed=2, languages=("en", "es"), engines=engines.ENGINES))
    assert all(s.engine == "espeak" for s in specs if s.language != "en")
    per_engine = collections.Counter(s.engine for s in specs if s.language == "en")
    assert max(per_engine.values()) - min(per_engine.values()) <= 3, per_engine
    held = {(v.engine, v.name) for v in engines.VOICES if v.held_out}
    assert held == {("espeak", "m7"), ("espeak", "f4"), ("festival", "ked_diphone"), ("flite", "awb")}
    for split in SPLITS:
        used = {(s.engine, s.variant) for s in specs if s.split == split}
        if split == "test":
            assert {("festival", "ked_diphone"), ("flite", "awb"), ("espeak", "m7")} <= used
            assert used - held, "test also has seen voices"
        else:
            assert not used & held, (split, used & held)


def test_espeak_only_plan_is_unchanged_by_the_engine_option():
    plain = plan_corpus(SynthConfig(clips=120, seed=4))
    explicit = plan_corpus(SynthConfig(clips=120, seed=4, engines=("espeak",)))
    assert plain == explicit and {s.engine for s in plain} == {"espeak"}
    with pytest.raises(ValueError, match="speak only en; --languages es needs espeak"):
        SynthConfig(clips=10, languages=("en", "es"), engines=("flite",)).check()
    with pytest.raises(ValueError, match="--engines: unknown say"):
        engines.parse_engines("espeak,say")


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    if set(FOUND) != {"festival", "flite"}:
        pytest.skip("festival and flite not both installed (make install-dev as root installs them)")
    root = tmp_path_factory.mktemp("mixed") / "a"
    config = SynthConfig(clips=12, seed=3, languages=("en",), engines=engines.ENGINES, duration=2.0)
    generate_corpus(root, config, workers=2)
    return root, config


def test_mixed_corpus_records_engine_and_voice_and_is_reproducible(mixed, tmp_path):
    root, config = mixed
    corpus = Corpus(root)
    by_engine = collections.Counter(r.extra["engine"] for r in corpus)
    assert set(by_engine) == set(engines.ENGINES)
    for rec in corpus:
        engine, voice = rec.extra["engine"], rec.extra["voice"]
        if engine == "espeak":  # eSpeak's voice name as before: language+variant
            assert rec.speaker == voice and voice.startswith("en+"), (rec.speaker, voice)
            name = voice.split("+", 1)[1]
        else:
            assert rec.speaker == f"{engine}:{voice}"
            name = voice
        entry = next(v for v in engines.VOICES if (v.engine, v.name) == (engine, name))
        assert rec.extra["voice_held_out"] == entry.held_out and (not entry.held_out or rec.split == "test")
    meta = json.loads((root / "corpus.json").read_text())
    assert meta["generator"]["engines"] == list(engines.ENGINES)
    assert corpus_summary(root)["engines"] == dict(sorted(by_engine.items()))
    again = tmp_path / "b"
    generate_corpus(again, config, workers=1)
    files = [p.relative_to(root) for p in sorted(root.rglob("*")) if p.is_file()]
    assert [f for f in files if (root / f).read_bytes() != (again / f).read_bytes()] == []


def test_cli_names_a_missing_engine_and_goes_on(tmp_path, monkeypatch):
    monkeypatch.setattr(festival, "executable", lambda: None)
    out = tmp_path / "c"
    res = CliRunner().invoke(app, ["corpus", "synth", str(out), "--clips", "3", "--languages", "en",
                                   "--duration", "1.5"])
    assert res.exit_code == 0, res.output
    assert "festival is not installed: skipping its voices (apt-get install festival" in res.output
    assert {r.extra["engine"] for r in Corpus(out)} <= {"espeak", "flite"}
    res = CliRunner().invoke(app, ["corpus", "synth", str(tmp_path / "d"), "--clips", "3", "--engines", "festival"])
    assert res.exit_code == 1 and "festival not installed" in res.output


def test_hts_voice_is_skipped_with_a_reason_without_pyworld(monkeypatch):
    if "cmu_us_slt_arctic_hts" not in FOUND.get("festival", ()):
        pytest.skip("the Festival HTS voice is not installed here")
    monkeypatch.setattr(engines.voice_shift, "have_pyworld", lambda: False)
    found, missing = engines.available(("festival",))
    assert "cmu_us_slt_arctic_hts" not in found["festival"] and "kal_diphone" in found["festival"]
    assert any("cmu_us_slt_arctic_hts needs pyworld" in m and "pip install pyworld" in m for m in missing)
