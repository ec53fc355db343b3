import json

import numpy as np
import pytest
import soundfile as sf

from emodiffusion import fileio
from emodiffusion.data.corpus import ClipRecord, Corpus, CorpusError, CorpusWriter, read_manifest
from emodiffusion.data.validate import corpus_summary, format_summary, validate_corpus
from tests.helpers import make_tiny_corpus


def test_write_read_roundtrip(tmp_path):
    root = make_tiny_corpus(tmp_path / "c")
    c = Corpus(root)
    assert len(c) == 6 and len(c.split("train")) == 4
    rec = c.records[1]
    bs = c.load_blendshapes(rec)
    assert bs.shape == (57, 51) and bs.dtype == np.float32
    audio = c.load_audio(rec)
    assert audio.shape == (57 * 640,)
    assert rec.emotion == "angry" and rec.language == "en" and rec.duration == pytest.approx(57 / 25)
    assert validate_corpus(root).ok


def test_writer_refuses_existing_corpus_and_bad_clips(tmp_path):
    root = make_tiny_corpus(tmp_path / "c")
    with pytest.raises(fileio.OutputExistsError, match="already holds a corpus"):
        CorpusWriter(root)
    w = CorpusWriter(tmp_path / "d")
    with pytest.raises(CorpusError, match="frames x 51"):
        w.add("a", np.zeros(640, np.float32), np.zeros((1, 52), np.float32), split="train")
    with pytest.raises(CorpusError, match="refusing to clip"):
        w.add("b", np.full(640, 1.5, np.float32), np.zeros((1, 51), np.float32), split="train")
    with pytest.raises(CorpusError, match="split"):
        w.add("c", np.zeros(640, np.float32), np.zeros((1, 51), np.float32), split="training")
    with pytest.raises(CorpusError, match="unknown emotion"):
        w.add("d", np.zeros(640, np.float32), np.zeros((1, 51), np.float32), split="train", emotion="bored")


def test_manifest_errors_name_the_line(tmp_path):
    root = make_tiny_corpus(tmp_path / "c")
    lines = (root / "clips.jsonl").read_text().splitlines()
    bad = json.loads(lines[2])
    bad["split"] = "dev"
    lines[2] = json.dumps(bad)
    (root / "clips.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(CorpusError, match=r"clips.jsonl:3: field 'split'"):
        read_manifest(root)
    lines[2] = "{not json"
    (root / "clips.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(CorpusError, match=r"clips.jsonl:3: not valid JSON"):
        read_manifest(root)


def test_validate_lists_every_problem_with_its_file(tmp_path):
    root = make_tiny_corpus(tmp_path / "c")
    recs = read_manifest(root)
    # 1: NaN values; 2: out of range; 3: missing audio; 4: audio much shorter than animation;
    # 5: wrong shape
    bs = np.load(root / recs[0].blendshapes)
    bs[3, 17] = np.nan
    np.save(root / recs[0].blendshapes, bs)
    bs = np.load(root / recs[1].blendshapes)
    bs[5, 41] = 1.7
    np.save(root / recs[1].blendshapes, bs)
    (root / recs[2].audio).unlink()
    sf.write(root / recs[3].audio, np.zeros(640 * 10, np.float32), 16000)
    np.save(root / recs[4].blendshapes, np.zeros((recs[4].frames, 50), np.float32))
    report = validate_corpus(root)
    text = "\n".join(map(str, report.problems))
    assert not report.ok
    assert f"{recs[0].blendshapes}: 1 NaN" in text
    assert "values outside" in text and "channel browDownLeft" in text
    assert f"{recs[2].audio}: missing" in text
    assert "must agree within one frame" in text and recs[3].audio in text
    assert "shape (" in text and recs[4].blendshapes in text
    assert report.clips_checked == 6


def test_summary_counts(tmp_path):
    root = make_tiny_corpus(tmp_path / "c")
    s = corpus_summary(root)
    assert s["clips"] == 6 and s["splits"] == {"test": 1, "train": 4, "val": 1}
    assert s["speakers"] == {"spk0": 3, "spk1": 3}
    assert s["frames"] == sum(50 + 7 * i for i in range(6))
    assert 0.0 <= s["channels"]["jawOpen"]["min"] <= s["channels"]["jawOpen"]["max"] <= 1.0
    text = format_summary(s)
    assert "clips 6" in text and "train: 4" in text


def test_record_json_roundtrip_and_unknown_fields():
    r = ClipRecord(id="x", audio="a.wav", blendshapes="b.npy", fps=25, frames=10, duration=0.4, split="val",
                   emotion="Fearful", emotion_segments=[[0, 5, "sad", 1.0], [5, 10, "happy", 0.5]])
    r2 = ClipRecord.from_json(r.to_json())
    assert r2.emotion == "scared" and r2.emotion_segments == r.emotion_segments
    with pytest.raises(CorpusError, match="unknown field"):
        ClipRecord.from_json({**r.to_json(), "colour": 1})


def test_atomic_write_refuses_overwrite_and_keeps_plain_mode(tmp_path):
    import os
    import stat

    p = fileio.write_text(tmp_path / "a.txt", "one")
    with pytest.raises(fileio.OutputExistsError):
        fileio.write_text(p, "two")
    assert p.read_text() == "one"
    fileio.write_text(p, "two", overwrite=True)
    assert p.read_text() == "two"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".tmp.txt")]  # no temporary left behind
