"""The shared import pipeline: resampling, audio pairing and alignment, emotions, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import soundfile as sf
from typer.testing import CliRunner

from emodiffusion.blendshapes import APPLE_52, MODEL_51
from emodiffusion.cli.corpus_import import app
from emodiffusion.data.corpus import Corpus
from emodiffusion.data.importers import CaptureImportError, ImportOptions, import_captures, parse_emotion_map
from emodiffusion.data.importers.common import resolve_emotion
from emodiffusion.data.importers.write_corpus import align_audio, find_audio
from emodiffusion.data.importers.resampling import gap_frames, grid_frame_count, resample_to_grid

from tests.test_import_livelinkface import ramp_values, timecodes, write_take

runner = CliRunner()


def write_wav(path, seconds, sr=16000, tone=None):
    n = int(round(seconds * sr))
    x = np.zeros(n, np.float32) if tone is None else (0.2 * np.sin(2 * np.pi * tone * np.arange(n) / sr)).astype(np.float32)
    sf.write(str(path), x, sr)
    return path


# ---- resampling ---------------------------------------------------------------------------------

def test_grid_frame_count_includes_both_ends():
    assert grid_frame_count(0.0, 25) == 1
    assert grid_frame_count(2.0, 25) == 51
    assert grid_frame_count(1.999, 25) == 50
    assert grid_frame_count(2.0 - 1e-9, 25) == 51  # float error on an exact grid point still counts


def test_resample_60_to_25_is_linear_interpolation():
    times = np.arange(61) / 60  # 1 s at 60 fps
    values = np.stack([np.sin(times), times ** 2], axis=1)
    grid = resample_to_grid(times, values, 25)
    assert grid.shape == (26, 2) and grid.dtype == np.float32
    for k in range(26):
        g = k / 25
        i = min(int(np.floor(g * 60 + 1e-9)), 59)
        w = (g - times[i]) * 60
        expected = values[i] * (1 - w) + values[i + 1] * w
        np.testing.assert_allclose(grid[k], expected, atol=1e-6)
    np.testing.assert_allclose(grid[[0, 5, 25]], values[[0, 12, 60]], atol=1e-6)  # shared instants are exact


def test_resample_irregular_times_and_errors():
    times = np.array([0.0, 0.1, 0.5])
    grid = resample_to_grid(times, np.array([[0.0], [1.0], [0.0]]), 10)
    np.testing.assert_allclose(grid[:, 0], [0, 1, 0.75, 0.5, 0.25, 0], atol=1e-6)
    with pytest.raises(ValueError, match="strictly increasing"):
        resample_to_grid(np.array([0.0, 0.2, 0.1]), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="start at 0"):
        resample_to_grid(np.array([0.5, 1.0]), np.zeros((2, 1)))


def test_gap_frames_lists_interpolated_frames():
    times = np.concatenate([np.arange(0, 31) / 30, 2.0 + np.arange(0, 31) / 30])  # 1 s hole after t = 1 s
    assert gap_frames(times, 25) == [[26, 49]]
    assert gap_frames(np.arange(60) / 30, 25) == []


# ---- audio ----------------------------------------------------------------------------------------

def test_align_audio_trims_pads_at_most_a_frame_and_refuses_short_audio(tmp_path):
    a, anim = tmp_path / "a.wav", tmp_path / "t.csv"
    x = np.arange(16000, dtype=np.float32) / 16000 * 0.5
    out, notes = align_audio(x, 0.0, 20, audio=a, anim=anim)  # 20 frames = 12800 samples
    assert out.size == 12800 and notes == {"audio_trimmed_s": 0.2}
    out, notes = align_audio(x, 0.1, 20, audio=a, anim=anim)  # the first frame at 0.1 s of audio
    assert out[0] == pytest.approx(x[1600]) and out.size == 12800 and notes["audio_offset_s"] == 0.1
    out, notes = align_audio(x[:12500], 0.0, 20, audio=a, anim=anim)  # short by under a frame: padded
    assert out.size == 12800 and np.all(out[12500:] == 0) and notes == {"audio_padded_s": 0.01875}
    out, notes = align_audio(x[:12000], -0.05, 20, audio=a, anim=anim)
    assert np.all(out[:800] == 0) and out[800] == x[0] and notes["audio_lead_silence_s"] == 0.05
    with pytest.raises(CaptureImportError, match=r"a\.wav: 0\.750 s of audio .* t\.csv animates 0\.760 s; expected audio at least as long"):
        align_audio(x[:12000], 0.0, 20, audio=a, anim=anim)
    with pytest.raises(CaptureImportError, match="only 1.000 s long"):
        align_audio(x, 2.0, 20, audio=a, anim=anim)
    loud, notes = align_audio(np.full(12800, 1.2, np.float32), 0.0, 20, audio=a, anim=anim)
    assert np.abs(loud).max() <= 1.0 and notes["audio_gain"] == pytest.approx(0.999 / 1.2, abs=1e-6)


def test_find_audio_rules(tmp_path):
    (tmp_path / "A_1_iPhone_cal.csv").write_text("x")
    (tmp_path / "A_1_iPhone.mov").write_bytes(b"")
    (tmp_path / "B.csv").write_text("x")
    (tmp_path / "B.wav").write_bytes(b"")
    (tmp_path / "B.mov").write_bytes(b"")
    assert find_audio(tmp_path / "A_1_iPhone_cal.csv", ".csv").name == "A_1_iPhone.mov"
    assert find_audio(tmp_path / "B.csv", ".csv").name == "B.wav"  # WAV preferred to the .mov
    (tmp_path / "C.csv").write_text("x")
    with pytest.raises(CaptureImportError, match=r"C\.csv: no audio found beside it .*--audio FILE, or --no-audio"):
        find_audio(tmp_path / "C.csv", ".csv")
    solo = tmp_path / "solo"
    solo.mkdir()
    (solo / "testset.csv").write_text("x")
    (solo / "audio.wav").write_bytes(b"")
    assert find_audio(solo / "testset.csv", ".csv").name == "audio.wav"  # the folder's only pair
    (solo / "other.csv").write_text("x")
    with pytest.raises(CaptureImportError):
        find_audio(solo / "testset.csv", ".csv")  # two captures: the lone audio is not assumed to be its


# ---- emotions ---------------------------------------------------------------------------------

def test_emotion_map_from_text_and_json(tmp_path):
    assert parse_emotion_map("Angry=angry, Fearful=scared") == {"Angry": "angry", "Fearful": "scared"}
    (tmp_path / "map.json").write_text(json.dumps({"Sad": "sadness"}))
    assert parse_emotion_map(str(tmp_path / "map.json")) == {"Sad": "sadness"}
    with pytest.raises(CaptureImportError, match="is not NAME=EMOTION"):
        parse_emotion_map("Angry")
    opts = ImportOptions(emotion_map={"Angry": "angry", "Fearful": "fearful", "calm_takes": "neutral"})
    assert resolve_emotion(tmp_path / "Angry_MySlate_164_iPhone_cal.csv", opts) == "angry"
    assert resolve_emotion(tmp_path / "Fearful.csv", opts) == "scared"  # alias to the paper's nine
    assert resolve_emotion(tmp_path / "calm_takes" / "take1.csv", opts) == "neutral"  # folder name
    with pytest.raises(CaptureImportError, match=r"Happy\.csv: --emotion-map has none of its names"):
        resolve_emotion(tmp_path / "Happy.csv", opts)
    fallback = ImportOptions(emotion="happy", emotion_map={"Angry": "angry"})
    assert resolve_emotion(tmp_path / "Happy.csv", fallback) == "happy"
    with pytest.raises(ValueError, match="unknown emotion 'furious'"):
        ImportOptions(emotion="furious")


# ---- whole imports ----------------------------------------------------------------------------------

def make_take(folder, stem, seconds=2.0, audio_seconds=None, fps=60):
    n = int(round(seconds * fps)) + 1
    values, a, b = ramp_values(n, fps)
    folder.mkdir(parents=True, exist_ok=True)
    write_take(folder / f"{stem}.csv", values, timecodes(n, fps=fps))
    if audio_seconds is not None:
        write_wav(folder / f"{stem}.wav", audio_seconds, sr=44100, tone=220)
    return a, b


def test_livelinkface_import_writes_a_consistent_corpus(tmp_path):
    a, b = make_take(tmp_path / "in", "Angry_1_iPhone", seconds=2.0, audio_seconds=2.3)
    report = import_captures("livelinkface", [tmp_path / "in"], tmp_path / "corpus",
                             ImportOptions(emotion_map={"Angry": "angry"}, speaker="s1", language="en"), echo=lambda s: None)
    corpus = Corpus(tmp_path / "corpus")
    (rec,) = corpus.records
    assert report.frames == rec.frames == 51 and rec.fps == 25
    assert rec.emotion == "angry" and rec.speaker == "s1" and rec.language == "en" and rec.split == "train"
    bs, audio, rot = corpus.load_blendshapes(rec), corpus.load_audio(rec), corpus.load_rotations(rec)
    assert bs.shape == (51, 51) and rot.shape == (51, 9)
    assert audio.size == 51 * 640 and rec.duration == pytest.approx(51 / 25)  # audio length and frames agree
    j = APPLE_52.index("jawOpen")
    np.testing.assert_allclose(bs[:, MODEL_51.index("jawOpen")], a[j] + b[j] * np.arange(51) / 25, atol=1e-5)
    assert rec.extra["audio_trimmed_s"] == pytest.approx(2.3 - 51 / 25, abs=1e-3)


def test_one_bad_file_means_nothing_is_written(tmp_path):
    make_take(tmp_path / "in", "good", audio_seconds=2.1)
    make_take(tmp_path / "in", "short", audio_seconds=1.0)
    with pytest.raises(CaptureImportError, match=r"1 of 2 file\(s\) cannot be imported; nothing was written:\n.*short\.wav"):
        import_captures("livelinkface", [tmp_path / "in"], tmp_path / "corpus", ImportOptions(), echo=lambda s: None)
    assert not (tmp_path / "corpus").exists()


def test_unreadable_audio_is_an_error_naming_it(tmp_path):
    make_take(tmp_path / "in", "t")
    (tmp_path / "in" / "t.wav").write_bytes(b"RIFF not really a wave file")
    with pytest.raises(CaptureImportError, match=r"t\.wav: cannot read audio"):
        import_captures("livelinkface", [tmp_path / "in" / "t.csv"], tmp_path / "c", ImportOptions(), echo=lambda s: None)


def test_mov_audio_track_is_read(tmp_path):
    av = pytest.importorskip("av")
    make_take(tmp_path / "take", "MySlate_7_iPhone_cal", seconds=1.0)
    with av.open(str(tmp_path / "take" / "MySlate_7_iPhone.mov"), "w") as container:
        stream = container.add_stream("pcm_s16le", rate=48000)
        stream.layout = "mono"
        tone = (0.25 * np.sin(2 * np.pi * 300 * np.arange(60000) / 48000) * 32767).astype(np.int16)
        frame = av.AudioFrame.from_ndarray(tone[None], format="s16", layout="mono")
        frame.rate = 48000
        for packet in list(stream.encode(frame)) + list(stream.encode(None)):
            container.mux(packet)
    import_captures("livelinkface", [tmp_path / "take"], tmp_path / "c", ImportOptions(), echo=lambda s: None)
    rec = Corpus(tmp_path / "c").records[0]
    audio = Corpus(tmp_path / "c").load_audio(rec)
    assert rec.extra["audio_source"].endswith("MySlate_7_iPhone.mov")
    assert audio.size == 26 * 640 and 0.2 < np.abs(audio).max() < 0.3


def test_repeated_stems_get_distinct_ids_and_no_audio_writes_silence(tmp_path):
    make_take(tmp_path / "x", "take", seconds=1.0)
    make_take(tmp_path / "y", "take", seconds=1.0)
    lines = []
    import_captures("livelinkface", [tmp_path / "x", tmp_path / "y"], tmp_path / "c", ImportOptions(no_audio=True), echo=lines.append)
    corpus = Corpus(tmp_path / "c")
    assert [r.id for r in corpus] == ["take", "take-2"]
    assert all(r.extra["audio"] == "none" for r in corpus)
    assert not corpus.load_audio(corpus.records[0]).any()
    assert len(lines) == 3 and lines[-1].startswith("2 clip(s), 52 frames (2.1 s), 0 bad row(s) skipped")


def test_explicit_audio_only_for_one_capture(tmp_path):
    make_take(tmp_path / "in", "a", seconds=1.0)
    make_take(tmp_path / "in", "b", seconds=1.0)
    wav = write_wav(tmp_path / "speech.wav", 1.2)
    with pytest.raises(CaptureImportError, match="--audio names one file but 2 captures were given"):
        import_captures("livelinkface", [tmp_path / "in"], tmp_path / "c", ImportOptions(audio=wav), echo=lambda s: None)
    import_captures("livelinkface", [tmp_path / "in" / "a.csv"], tmp_path / "c", ImportOptions(audio=wav, audio_offset=0.1),
                    echo=lambda s: None)
    rec = Corpus(tmp_path / "c").records[0]
    assert rec.extra["audio_source"] == str(wav) and rec.extra["audio_offset_s"] == 0.1
    with pytest.raises(CaptureImportError, match="--audio and --no-audio exclude each other"):
        ImportOptions(audio=wav, no_audio=True)


def test_cli_livelinkface_end_to_end(tmp_path):
    make_take(tmp_path / "in", "Sad_3_iPhone", seconds=1.0, audio_seconds=1.1)
    args = ["livelinkface", str(tmp_path / "in"), "-o", str(tmp_path / "c"), "--emotion-map", "Sad=sad", "--split", "val"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "clip Sad_3_iPhone: 26 frames at 25 fps" in result.output and "1 clip(s), 26 frames" in result.output
    rec = Corpus(tmp_path / "c").records[0]
    assert rec.split == "val" and rec.emotion == "sad"
    again = runner.invoke(app, args)  # an existing corpus is never replaced silently
    assert again.exit_code == 1 and "already holds a corpus" in again.output
    assert runner.invoke(app, args + ["--force"]).exit_code == 0
    dry = runner.invoke(app, ["livelinkface", str(tmp_path / "in"), "-o", str(tmp_path / "d"), "--dry-run"])
    assert dry.exit_code == 0 and "dry run: nothing written" in dry.output and not (tmp_path / "d").exists()
    bad = runner.invoke(app, ["livelinkface", str(tmp_path / "nothing"), "-o", str(tmp_path / "e")])
    assert bad.exit_code == 1 and "no such file or folder" in bad.output
    split = runner.invoke(app, args[:4] + ["--split", "dev", "--force"])
    assert split.exit_code == 1 and "--split is 'dev'" in split.output


@pytest.mark.parametrize("command", ["livelinkface", "beat", "emotalk", "audio2face"])
def test_every_command_has_help(command):
    result = runner.invoke(app, [command, "--help"])
    assert result.exit_code == 0
    for option in ("--out", "--emotion-map", "--skip-bad-rows", "--no-audio", "--force", "--split"):
        assert option in result.output
