"""The importers on the real captures in ../shared/data/real (skipped when absent)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from typer.testing import CliRunner

from emodiffusion.blendshapes import APPLE_52, MODEL_51
from emodiffusion.cli.corpus_import import app
from emodiffusion.data.corpus import Corpus
from emodiffusion.data.importers import CaptureImportError, ImportOptions, import_captures, read_livelinkface_csv
from emodiffusion.data.importers.common import ACCEPTED_RANGE

BROKEN = {"S88-001.csv": (277, 384), "apfel.csv": (35, 224)}  # bad rows, first bad line


def test_livelinkface_takes_broken_rows(shared_dir):
    folder = shared_dir / "data" / "real" / "livelinkface-takes"
    files = sorted(folder.glob("*.csv"))
    assert len(files) == 6
    for path in files:
        if path.name in BROKEN:
            count, first = BROKEN[path.name]
            with pytest.raises(CaptureImportError) as err:
                read_livelinkface_csv(path)
            msg = str(err.value)
            assert path.name in msg and f"{count} bad rows" in msg and f"lines {first}, " in msg
            assert "2 fields, expected 63 as in the header (BlendshapeCount 0: the app tracked no face)" in msg
            take = read_livelinkface_csv(path, skip_bad_rows=True)
            assert len(take.bad_rows) == count and take.bad_rows[0] == first
        else:
            take = read_livelinkface_csv(path)
            assert take.bad_rows == []
        assert take.fps == 60  # 60 fps timecodes stepping by 2
        assert np.median(np.diff(take.times)) == pytest.approx(2 / 60, abs=1e-4)
        assert ACCEPTED_RANGE[0] <= take.values.min() and take.values.max() <= ACCEPTED_RANGE[1]
        grid, rotations = take.to_grid()
        assert grid.shape[1] == 51 and rotations.shape == (grid.shape[0], 9)
        assert grid.shape[0] == int(np.floor(take.times[-1] * 25 + 1e-6)) + 1
    # real overshoot above 1 is kept as measured, not clipped
    assert read_livelinkface_csv(folder / "apfel.csv", skip_bad_rows=True).values.max() == pytest.approx(1.0759, abs=1e-3)


def test_livelinkface_takes_import_with_skip(shared_dir, tmp_path):
    folder = shared_dir / "data" / "real" / "livelinkface-takes"
    lines = []
    report = import_captures("livelinkface", [folder], tmp_path / "c", ImportOptions(no_audio=True, skip_bad_rows=True),
                             echo=lines.append)
    assert report.skipped_rows == 277 + 35 and len(report.records) == 6
    assert any("S88-001.csv" in line and "277 bad rows skipped" in line for line in lines)
    s88 = next(r for r in Corpus(tmp_path / "c") if r.id == "S88-001")
    assert s88.extra["skipped_rows"] == 277 and s88.extra["gaps"]  # the tracking loss is reported as gaps


def test_livelinkface_emotion_takes_with_emotion_map(shared_dir, tmp_path):
    folder = shared_dir / "data" / "real" / "livelinkface-emotion"
    result = CliRunner().invoke(app, [
        "livelinkface", str(folder), "-o", str(tmp_path / "c"), "--no-audio",
        "--emotion-map", "Angry=angry,Fearful=scared,Sad=sad,Happy=happy", "--speaker", "neurosync"])
    assert result.exit_code == 0, result.output
    corpus = Corpus(tmp_path / "c")
    assert Counter(r.emotion for r in corpus) == {"angry": 3, "scared": 3, "sad": 3, "happy": 1}
    for rec in corpus:
        assert rec.extra["audio"] == "none" and rec.extra["source_fps"] == 60
        assert 30 * 25 <= rec.frames <= 51 * 25 and rec.duration == pytest.approx(rec.frames / 25)
        assert corpus.load_rotations(rec).shape == (rec.frames, 9)
    assert "10 clip(s)" in result.output


def _corr_at_lag(x, y, lag):
    if lag > 0:
        x, y = x[lag:], y[:-lag]
    elif lag < 0:
        x, y = x[:lag], y[-lag:]
    return float(np.corrcoef(x, y)[0, 1])


def test_livelinkface_speech_jaw_in_sync_with_loudness(shared_dir, tmp_path):
    folder = shared_dir / "data" / "real" / "livelinkface-speech"  # testset.csv + audio.wav
    import_captures("livelinkface", [folder], tmp_path / "c", ImportOptions(), echo=lambda s: None)
    corpus = Corpus(tmp_path / "c")
    (rec,) = corpus.records
    assert rec.extra["audio_source"].endswith("audio.wav")
    bs, audio = corpus.load_blendshapes(rec), corpus.load_audio(rec)
    assert rec.frames == 508 and audio.size == 508 * 640  # 20.32 s of curves; audio cut to match
    jaw = bs[:, MODEL_51.index("jawOpen")]
    rms = np.sqrt(np.mean(audio.reshape(rec.frames, 640) ** 2, axis=1))  # loudness on the 25 fps grid
    at0 = _corr_at_lag(jaw, rms, 0)
    assert at0 > 0.2
    assert at0 > _corr_at_lag(jaw, rms, 10) and at0 > _corr_at_lag(jaw, rms, -10)
    # the values come straight from the CSV's JawOpen column, by name
    take = read_livelinkface_csv(folder / "testset.csv")
    assert jaw[0] == pytest.approx(take.values[0, APPLE_52.index("jawOpen")], abs=1e-6)
