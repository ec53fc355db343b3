"""The real-speech lip-sync measures on hand-made cases, the alignment cache, and the aligner on a real clip."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from emodiffusion import lipsync as L
from emodiffusion import phone_alignment as PA
from emodiffusion.phone_alignment import Alignment, AlignmentCache, Segment

ROOT = Path(__file__).resolve().parents[1]
SPEECH = ROOT.parent / "shared" / "data" / "real" / "speech"


def test_auc_known_values_and_ties():
    assert L.auc([2, 3], [0, 1]) == 1.0
    assert L.auc([0, 1], [2, 3]) == 0.0
    # a = [1, 3], b = [2, 0]: of the 4 pairs 1>0, 3>2 and 3>0 hold -> 3/4
    assert L.auc([1, 3], [2, 0]) == pytest.approx(0.75)
    assert L.auc([1, 1], [1, 1]) == pytest.approx(0.5)  # every pair tied: half each
    assert L.auc([1, 2], [1]) == pytest.approx(0.75)    # one tie (half) and one win
    assert np.isnan(L.auc([], [1.0]))


def test_auc_matches_pairwise_count():
    rng = np.random.default_rng(0)
    a, b = rng.integers(0, 5, 40).astype(float), rng.integers(0, 5, 30).astype(float)
    brute = np.mean([(x > y) + 0.5 * (x == y) for x in a for y in b])
    assert L.auc(a, b) == pytest.approx(brute)


def seg(*items):
    out, t = [], 0.0
    for label, dur in items:
        out.append(Segment(label, t, t + dur))
        t += dur
    return tuple(out)


def test_phone_frames_take_the_phone_at_each_frame_time():
    # frames at 0, 40, 80, 120, 160 ms; 'SIL' spans 0-30 ms, 'AA' 30-90 ms, 'M' 90-130 ms, then nothing
    phones = seg(("SIL", 0.03), ("AA", 0.06), ("M", 0.04))
    assert list(L.phone_frames(phones, 5)) == ["SIL", "AA", "AA", "M", ""]
    assert list(L.phone_frames((), 2)) == ["", ""]
    with pytest.raises(ValueError, match="time order"):
        L.phone_frames((Segment("A", 0.1, 0.2), Segment("B", 0.0, 0.1)), 3)


def test_class_masks_from_phone_segments():
    labels = L.phone_frames(seg(("SIL", 0.02), ("AA", 0.08), ("M", 0.04), ("IY", 0.04), ("UW", 0.04)), 6)
    first, second = L.class_masks(labels, L.CONTRASTS[0])  # open vowels vs closures + silence
    assert list(first) == [False, True, True, False, False, False]
    assert list(second) == [True, False, False, True, False, False]
    first, second = L.class_masks(labels, L.CONTRASTS[1])  # vs bilabials only: silence is in neither class
    assert list(second) == [False, False, False, True, False, False]
    first, second = L.class_masks(labels, L.CONTRASTS[2])  # rounded vs spread
    assert list(first) == [False, False, False, False, False, True] and list(second) == [False] * 4 + [True, False]


def test_lag_search_finds_a_planted_delay_of_two_frames():
    rng = np.random.default_rng(1)
    labels = np.array(rng.choice(["AA", "M", "SIL", "T"], 400), dtype=object)
    truth = np.isin(labels, L.OPEN_VOWELS).astype(float)
    delayed = np.concatenate([np.zeros(2), truth[:-2]])  # the mouth opens two frames after the vowel
    by_lag = L.lagged_auc([delayed], [labels], L.CONTRASTS[0])
    assert L.best_lag(by_lag) == 2 and by_lag[2] == pytest.approx(1.0)
    assert by_lag[0] < 0.9
    early = np.concatenate([truth[1:], np.zeros(1)])
    assert L.best_lag(L.lagged_auc([early], [labels], L.CONTRASTS[0])) == -1


def test_lagged_auc_pools_all_frames_of_all_clips():
    lab_a = np.array(["AA", "M"], dtype=object)
    lab_b = np.array(["AA", "M", "M"], dtype=object)
    v_a, v_b = np.array([1.0, 0.0]), np.array([0.5, 0.7, 0.2])
    pooled = L.lagged_auc([v_a, v_b], [lab_a, lab_b], L.CONTRASTS[1], lags=[0])[0]
    assert pooled == pytest.approx(L.auc([1.0, 0.5], [0.0, 0.7, 0.2]))  # not the mean of per-clip AUCs
    with pytest.raises(ValueError, match="frame labels"):
        L.lagged_auc([v_a], [lab_b], L.CONTRASTS[1])


def test_best_lag_prefers_the_smaller_lag_on_ties():
    assert L.best_lag({-1: 0.8, 0: 0.8, 1: 0.8}) == 0
    assert L.best_lag({-2: 0.9, 2: 0.9, 0: 0.5}) == -2
    assert L.best_lag({0: float("nan"), 1: 0.6}) == 1


def test_conditions_are_seeded_and_at_the_stated_level():
    a = np.sin(np.arange(16000) / 7.0).astype(np.float32) * 0.3
    n = L.add_white_noise(a, 10.0, seed=3)
    assert np.array_equal(n, L.add_white_noise(a, 10.0, seed=3))
    snr = 10 * np.log10(np.mean(a.astype(float) ** 2) / np.mean((n - a).astype(float) ** 2))
    assert snr == pytest.approx(10.0, abs=0.2)
    ir = L.room_impulse_response(0.5, 0.0, seed=0)
    assert ir[0] == 1.0 and np.sum(ir[1:] ** 2) == pytest.approx(1.0)  # DRR 0 dB
    tail = ir[1:] ** 2
    assert tail[:800].sum() > 10 * tail[-800:].sum()  # it decays
    r = L.reverberate(a, seed=0)
    assert np.sqrt(np.mean(r.astype(float) ** 2)) == pytest.approx(np.sqrt(np.mean(a.astype(float) ** 2)), rel=1e-3)


def test_score_and_loudness_row_on_a_made_up_clip():
    # 1 s: loud (open vowel) and silent (closure) halves alternating every 0.2 s
    sr, t = 16000, np.arange(16000)
    loud = ((t // 3200) % 2 == 0)
    audio = (np.sin(t / 5.0) * np.where(loud, 0.5, 0.0)).astype(np.float32)
    phones = tuple(Segment("AA" if k % 2 == 0 else "M", k * 0.2, (k + 1) * 0.2) for k in range(5))
    clip = L.RealClip("made-up", Path("none"), "", audio=audio, alignment=Alignment((), phones))
    res = L.run_benchmark(L.LoudnessEnvelope(), [clip], conditions=["clean"])["clean"]
    assert res["frames"] == 25
    assert res["open_vs_closure"]["lag0"] > 0.95
    assert res["jaw_loudness_corr"] == pytest.approx(1.0)
    assert np.isnan(res["rounded_vs_spread"]["lag0"])


def test_cache_hit_and_miss_on_a_changed_transcript(tmp_path, monkeypatch):
    calls = []

    def fake_align(audio, transcript, *, where, pronunciations=None):
        calls.append(transcript)
        return Alignment((Segment("hi", 0.0, 0.3),), seg(("HH", 0.1), ("AY", 0.2)))

    monkeypatch.setattr(PA, "align", fake_align)
    audio = np.zeros(1600, np.float32)
    cache = AlignmentCache(tmp_path)
    first = cache.get("clip1", audio, "hi")
    assert cache.get("clip1", audio, "hi") == first and calls == ["hi"] and cache.hits == 1
    stored = json.loads((tmp_path / "clip1.json").read_text())
    assert stored["transcript"] == "hi" and stored["phones"][1] == ["AY", 0.1, 0.3]
    cache.get("clip1", audio, "hi there")  # changed transcript: aligned again
    assert calls == ["hi", "hi there"] and cache.misses == 2
    cache.get("clip1", audio + 0.01, "hi there")  # changed audio: aligned again
    assert len(calls) == 3
    with pytest.raises(PA.AlignmentError, match="clip name"):
        cache.path("../escape")


def test_transcript_words():
    assert PA.transcript_words('And so, my "fellow" Americans -- don\'t!') == ["and", "so", "my", "fellow", "americans", "don't"]


@pytest.mark.skipif(not (SPEECH / "misc" / "jfk.flac").exists(), reason="../shared/data/real/speech/misc/jfk.flac absent")
def test_aligner_on_a_real_clip():
    pytest.importorskip("pocketsphinx", reason="pocketsphinx not installed (pip install 'emodiffusion[lipsync]')")
    from emodiffusion.audio.loading import load_audio

    audio = load_audio(SPEECH / "misc" / "jfk.flac", 16000)
    text = (SPEECH / "misc" / "jfk.txt").read_text()
    al = PA.align(audio, text, where="jfk")
    starts = [p.start for p in al.phones]
    assert starts == sorted(starts) and al.phones[0].start == 0.0
    assert all(abs(a.end - b.start) < 1e-9 for a, b in zip(al.phones, al.phones[1:]))  # contiguous
    assert al.phones[-1].end == pytest.approx(len(audio) / 16000, abs=0.03)  # covers the audio
    words = [w for w in al.words if w.label == "country"]
    assert len(words) == 2
    inside = [p.label for p in al.phones if words[0].start <= p.start < words[0].end]
    assert inside == ["K", "AH", "N", "T", "R", "IY"]
    with pytest.raises(PA.AlignmentError, match=r"jfk: word\(s\) 'zxqvw'"):
        PA.align(audio, text + " zxqvw", where="jfk")


def test_evaluate_command_needs_a_corpus_without_real_speech(tmp_path):
    from typer.testing import CliRunner

    from emodiffusion.cli import app

    r = CliRunner().invoke(app, ["evaluate", "--output", str(tmp_path / "e")])
    assert r.exit_code == 2 and "--corpus is needed" in r.output
    r = CliRunner().invoke(app, ["evaluate", "--real-speech", str(tmp_path / "nowhere"), "--output", str(tmp_path / "e")])
    assert r.exit_code == 2 and "nowhere: no such folder" in r.output


@pytest.mark.skipif(not (SPEECH / "misc" / "jfk.flac").exists(), reason="../shared/data/real/speech/misc/jfk.flac absent")
def test_evaluate_command_real_speech_on_one_clip(tmp_path):
    pytest.importorskip("pocketsphinx", reason="pocketsphinx not installed (pip install 'emodiffusion[lipsync]')")
    import shutil

    from typer.testing import CliRunner

    from emodiffusion.cli import app

    (tmp_path / "data" / "misc").mkdir(parents=True)
    for name in ("jfk.flac", "jfk.txt"):
        shutil.copy(SPEECH / "misc" / name, tmp_path / "data" / "misc" / name)
    out = tmp_path / "res" / "ev"
    r = CliRunner().invoke(app, ["evaluate", "--real-speech", str(tmp_path / "data"), "--seeds", "1", "--steps", "2",
                                 "--temperature", "0", "--output", str(out)])
    assert r.exit_code == 0, r.output
    doc = json.loads(out.with_suffix(".json").read_text())
    row = next(iter(doc["rows"].values()))
    assert set(row) == set(L.CONDITIONS) and 0.0 <= row["clean"]["open_vs_closure"]["lag0"] <= 1.0
    assert (tmp_path / "res" / "real_speech_alignments" / "jfk.json").exists()
    assert "open vowels vs closures" in out.with_suffix(".md").read_text()


def test_results_section_is_inserted_then_replaced_and_kept_by_the_main_report(tmp_path):
    from benchmarks.real_speech_lipsync import SECTION, replace_section
    from benchmarks.results_report import _keep_lipsync_section

    doc = "# R\n\n## Table 2\nrows\n\n## Configurations\nconf\n"
    once = replace_section(doc, f"{SECTION}\n\nfirst\n")
    assert once == f"# R\n\n## Table 2\nrows\n\n{SECTION}\n\nfirst\n\n## Configurations\nconf\n"
    twice = replace_section(once, f"{SECTION}\n\nsecond\n")
    assert twice == once.replace("first", "second")
    assert replace_section(replace_section(doc + f"{SECTION}\n\nold\n", f"{SECTION}\n\nnew\n"), f"{SECTION}\n\nnew\n") \
        == doc + f"{SECTION}\n\nnew\n"
    path = tmp_path / "results.md"
    path.write_text(twice)
    assert _keep_lipsync_section(path, doc) == twice  # the report's rewrite keeps the section


def test_synthetic_lipsync_takes_english_clips_of_the_asked_engines_and_pads_one_frame_only():
    from types import SimpleNamespace

    from benchmarks.synthetic_lipsync import corpus_clips, fit_frames

    recs = [SimpleNamespace(id="a", audio="a.wav", language="en", text="one", extra={"engine": "festival"}),
            SimpleNamespace(id="b", audio="b.wav", language="en", text="two", extra={"engine": "espeak"}),
            SimpleNamespace(id="c", audio="c.wav", language="es", text="tres", extra={"engine": "festival"}),
            SimpleNamespace(id="d", audio="d.wav", language="en", text="four", extra=None)]  # version 1: eSpeak
    corpus = SimpleNamespace(split=lambda s: recs if s == "test" else [], path=lambda rel: Path(rel),
                             load_audio=lambda rec: np.zeros(640))
    clips, engine = corpus_clips(corpus, ["test", "val"], ["festival"])
    assert [c.name for c in clips] == ["a"] and engine == {"a": "festival"}
    clips, engine = corpus_clips(corpus, ["test"], None)
    assert [c.name for c in clips] == ["a", "b", "d"] and engine["d"] == "espeak"
    y = np.arange(10.0)[:, None].repeat(51, 1)
    assert fit_frames(y, 11).shape == (11, 51) and np.array_equal(fit_frames(y, 11)[-1], y[-1])
    assert np.array_equal(fit_frames(y, 9), y[:9])
    with pytest.raises(ValueError, match="more than one frame apart"):
        fit_frames(y, 12)
