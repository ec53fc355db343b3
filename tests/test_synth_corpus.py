"""The synthetic corpus: reproducible, balanced, disjoint splits, held-out voices, the CLI."""

from __future__ import annotations

import collections
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from emodiffusion.cli import app
from emodiffusion.data.corpus import Corpus, SPLITS, frames_for_duration
from emodiffusion.data.synth import prosody
from emodiffusion.data.synth.generate import CELLS, SynthConfig, generate_corpus, plan_corpus
from emodiffusion.data.synth.sentences import LANGUAGES, draw_phrases, phrase_space_size, split_phrase
from emodiffusion.fileio import OutputExistsError


def _files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "a"
    summary = generate_corpus(root, SynthConfig(clips=40, seed=5), workers=2)
    return root, summary


def test_same_seed_gives_a_byte_identical_corpus(tiny, tmp_path):
    root, _ = tiny
    again = tmp_path / "b"
    generate_corpus(again, SynthConfig(clips=40, seed=5), workers=1)  # worker count does not matter
    a, b = _files(root), _files(again)
    assert len(a) == 2 + 2 * 40 and a.keys() == b.keys()
    assert [k for k in a if a[k] != b[k]] == []
    other = tmp_path / "c"
    generate_corpus(other, SynthConfig(clips=40, seed=6), workers=2)
    c = _files(other)
    assert sum(a[k] != c[k] for k in a if k.endswith(".wav")) > 30


def test_tiny_corpus_reads_back_with_consistent_files(tiny):
    root, summary = tiny
    corpus = Corpus(root)
    assert len(corpus) == 40 and summary["clips"] == 40
    assert {r.language for r in corpus} == set(LANGUAGES)
    for rec in corpus:
        bs = corpus.load_blendshapes(rec)
        audio = corpus.load_audio(rec)
        assert bs.shape == (rec.frames, 51) and bs.dtype == np.float32
        assert rec.frames == frames_for_duration(len(audio) / 16000)
        assert 0.0 <= bs.min() and bs.max() <= 1.0
        assert 1.5 < rec.duration < 8.0 and rec.text and rec.speaker.startswith(rec.language + "+")
    changed = [r for r in corpus if r.emotion_segments]
    assert len(changed) == 4
    for rec in changed:
        (a0, a1, e1, _), (b0, b1, e2, i2) = rec.emotion_segments
        assert a0 == 0 and a1 == b0 and b1 == rec.frames and e1 != e2
        assert (e2, i2) == (rec.emotion, rec.intensity)  # the label is the emotion the clip ends in
    meta = json.loads((root / "corpus.json").read_text())
    assert meta["generator"]["seed"] == 5 and meta["channels"][17] == "jawOpen"


def test_labels_and_languages_are_balanced_within_each_split():
    specs = plan_corpus(SynthConfig(clips=2000, seed=0))
    sizes = collections.Counter(s.split for s in specs)
    assert sizes == {"train": 1600, "val": 200, "test": 200}
    for split in SPLITS:
        mine = [s for s in specs if s.split == split]
        cells = collections.Counter((s.emotion, s.intensity) for s in mine)
        assert set(cells) == set(CELLS)
        assert max(cells.values()) - min(cells.values()) <= 1, (split, cells)
        langs = collections.Counter(s.language for s in mine)
        assert max(langs.values()) - min(langs.values()) <= 1, (split, langs)
    per_emotion = collections.Counter(s.emotion for s in specs)
    assert max(per_emotion.values()) - min(per_emotion.values()) <= 3


def test_no_phrase_is_shared_between_clips_or_splits():
    specs = plan_corpus(SynthConfig(clips=2000, seed=0))
    by_split = {split: set() for split in SPLITS}
    total = 0
    for s in specs:
        by_split[s.split].update(p.text for p in s.phrases)
        total += len(s.phrases)
    assert sum(len(v) for v in by_split.values()) == total  # every reserved phrase is distinct
    assert not (by_split["train"] & by_split["val"]) and not (by_split["train"] & by_split["test"])
    assert not (by_split["val"] & by_split["test"])


def test_held_out_voices_appear_only_in_test():
    specs = plan_corpus(SynthConfig(clips=400, seed=1))
    voices = {split: {s.variant for s in specs if s.split == split} for split in SPLITS}
    assert voices["train"] <= set(prosody.TRAIN_VARIANTS) and voices["val"] <= set(prosody.TRAIN_VARIANTS)
    assert set(prosody.TEST_VARIANTS) <= voices["test"]
    assert voices["test"] & set(prosody.TRAIN_VARIANTS)  # test also has seen voices on unseen text


def test_plan_depends_on_the_seed_only():
    a = plan_corpus(SynthConfig(clips=100, seed=3))
    b = plan_corpus(SynthConfig(clips=100, seed=3))
    c = plan_corpus(SynthConfig(clips=100, seed=4))
    assert a == b and a != c


def test_phrases_are_generated_and_distinct():
    for lang in LANGUAGES:
        assert phrase_space_size(lang) > 10_000
        phrases = draw_phrases(lang, 500, np.random.default_rng(0))
        assert len({p.text for p in phrases}) == 500
        first, second = split_phrase(phrases[0])
        assert first.words + second.words == phrases[0].words
    with pytest.raises(ValueError, match="unknown language"):
        draw_phrases("fr", 3, np.random.default_rng(0))


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="--languages: unknown fr"):
        SynthConfig(languages=("en", "fr")).check()
    with pytest.raises(ValueError, match="--clips must be at least 1"):
        SynthConfig(clips=0).check()
    with pytest.raises(ValueError, match="--duration"):
        SynthConfig(duration=0.2).check()


def test_voice_styles_interpolate_with_intensity():
    calm, half, full = (prosody.style_at("angry", i) for i in (0.0, 0.5, 1.0))
    assert (calm.pitch, calm.rate, calm.volume) == (prosody.FLAT.pitch, prosody.FLAT.rate, prosody.FLAT.volume)
    assert calm.volume < half.volume < full.volume and calm.rate < half.rate < full.rate
    assert prosody.style_at("sad", 1.0).pitch < prosody.FLAT.pitch < prosody.style_at("surprised", 1.0).pitch


def test_cli_writes_a_corpus_and_refuses_to_overwrite(tmp_path):
    runner = CliRunner()
    out = tmp_path / "cli"
    args = ["corpus", "synth", str(out), "--clips", "6", "--seed", "2", "--languages", "de,cmn", "--workers", "1"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "wrote 6 clips" in result.output and "de 3, cmn 3" in result.output
    assert len(Corpus(out)) == 6
    again = runner.invoke(app, args)
    assert again.exit_code == 1 and "already holds a corpus" in again.output
    assert runner.invoke(app, args + ["--force"]).exit_code == 0
    bad = runner.invoke(app, ["corpus", "synth", str(tmp_path / "x"), "--languages", "en,klingon"])
    assert bad.exit_code == 1 and "unknown klingon" in bad.output


def test_writer_refuses_existing_corpus_without_overwrite(tiny):
    root, _ = tiny
    with pytest.raises(OutputExistsError):
        generate_corpus(root, SynthConfig(clips=2, seed=5), workers=1)
