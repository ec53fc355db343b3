"""BEAT JSON, EmoTalk .npy and Audio2Face JSON: generated files with known values, bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import soundfile as sf

from emodiffusion.blendshapes import APPLE_52, MODEL_51, BlendshapeNameError, order
from emodiffusion.data.corpus import Corpus
from emodiffusion.data.importers import (
    CaptureImportError, ImportOptions, import_captures, read_audio2face_json, read_beat_json, read_emotalk_npy,
)

SR = 16000
QUIET = {"echo": lambda s: None}


def channel_curve(name, t):
    """A distinct, linear-in-time value per channel, so interpolation reproduces it exactly."""
    j = APPLE_52.index(name) if name in APPLE_52 else 0  # a misspelt name gets some value too
    return j / 100.0 + 0.02 * t


def write_wav(path, seconds, sr=SR):
    n = int(round(seconds * sr))
    sf.write(str(path), (0.1 * np.sin(np.arange(n) / 7.0)).astype(np.float32), sr)


def check_model51(bs, seconds_per_frame=1 / 25):
    t = np.arange(bs.shape[0]) * seconds_per_frame
    for i, name in enumerate(MODEL_51):
        np.testing.assert_allclose(bs[:, i], channel_curve(name, t), atol=1e-5, err_msg=name)


# ---- BEAT ---------------------------------------------------------------------------------------

def write_beat(path, n=121, fps=60.0, names=None, start=0.0):
    names = names or sorted(MODEL_51, reverse=True)  # 51 names, an order nobody else uses
    frames = [{"time": start + k / fps, "weights": [channel_curve(nm, k / fps) for nm in names]} for k in range(n)]
    path.write_text(json.dumps({"names": names, "frames": frames}))
    return path


def test_beat_known_values_by_name_resampled_with_audio(tmp_path):
    write_beat(tmp_path / "1_wayne_0_1_1.json")
    write_wav(tmp_path / "1_wayne_0_1_1.wav", 2.05)
    cap = read_beat_json(tmp_path / "1_wayne_0_1_1.json")
    assert cap.fps == 60 and cap.times[-1] == pytest.approx(2.0)
    import_captures("beat", [tmp_path], tmp_path / "c", ImportOptions(emotion="happy"), **QUIET)
    corpus = Corpus(tmp_path / "c")
    rec = corpus.records[0]
    bs = corpus.load_blendshapes(rec)
    assert bs.shape == (51, 51) and rec.emotion == "happy"
    check_model51(bs)
    assert corpus.load_audio(rec).size == 51 * 640


def test_beat_time_is_on_the_audio_clock(tmp_path):
    write_beat(tmp_path / "b.json", n=61, start=0.5)
    sr = SR
    x = np.zeros(int(2.0 * sr), np.float32)
    x[int(0.5 * sr):int(0.5 * sr) + 160] = 0.5  # a click where the first frame sits
    sf.write(str(tmp_path / "b.wav"), x, sr)
    import_captures("beat", [tmp_path / "b.json"], tmp_path / "c", ImportOptions(), **QUIET)
    corpus = Corpus(tmp_path / "c")
    audio = corpus.load_audio(corpus.records[0])
    assert np.argmax(np.abs(audio) > 0.25) < 10  # the click is at the clip's start
    assert corpus.records[0].extra["audio_offset_s"] == pytest.approx(0.5)


def test_beat_bad_input(tmp_path):
    path = write_beat(tmp_path / "b.json", n=10)
    data = json.loads(path.read_text())
    data["frames"][3]["weights"] = data["frames"][3]["weights"][:-1]
    data["frames"][5]["weights"][0] = float("nan")
    path.write_text(json.dumps(data))  # json writes NaN, as some exporters do
    with pytest.raises(CaptureImportError, match=r"b\.json: 2 bad rows \(frames\[3\], frames\[5\]\); first, frames\[3\]: weights: 50 values, expected 51"):
        read_beat_json(path)
    cap = read_beat_json(path, skip_bad_rows=True)
    assert cap.bad_rows == ["frames[3]", "frames[5]"] and cap.values.shape == (8, 51)
    (tmp_path / "bad.json").write_text('{"names": [1, 2}')
    with pytest.raises(CaptureImportError, match=r"bad\.json:1:\d+: not valid JSON"):
        read_beat_json(tmp_path / "bad.json")
    (tmp_path / "nonames.json").write_text('{"frames": []}')
    with pytest.raises(CaptureImportError, match="no 'names' field"):
        read_beat_json(tmp_path / "nonames.json")
    unknown = write_beat(tmp_path / "u.json", n=3, names=list(MODEL_51[:-1]) + ["noseSneerRigth"])
    with pytest.raises(BlendshapeNameError, match=r"u\.json: field 'names': unknown ARKit blendshape name 'noseSneerRigth'; did you mean noseSneerRight"):
        read_beat_json(unknown)
    short = write_beat(tmp_path / "s.json", n=3, names=list(MODEL_51[:-1]))
    with pytest.raises(BlendshapeNameError, match="missing blendshape.*noseSneerRight"):
        read_beat_json(short)
    back = write_beat(tmp_path / "back.json", n=5)
    data = json.loads(back.read_text())
    data["frames"][2]["time"] = 0.0
    back.write_text(json.dumps(data))
    with pytest.raises(CaptureImportError, match=r"frames\[2\]: time goes back"):
        read_beat_json(back)
    assert read_beat_json(back, fps=30).times[-1] == pytest.approx(4 / 30)  # --fps ignores the time fields


# ---- EmoTalk --------------------------------------------------------------------------------------

def test_emotalk_alphabetical_30fps_and_audio_length(tmp_path):
    samples = 32000  # 2 s of 16 kHz audio
    frames = math.ceil(samples / SR * 30)  # EmoTalk's rule: 60
    names = order("alphabetical52")
    t = np.arange(frames) / 30
    arr = np.stack([channel_curve(n, t) for n in names], axis=1).astype(np.float32)
    np.save(tmp_path / "clip.npy", arr)
    write_wav(tmp_path / "clip.wav", samples / SR)
    cap = read_emotalk_npy(tmp_path / "clip.npy")
    assert cap.fps == 30 and cap.values.shape == (60, 52)
    import_captures("emotalk", [tmp_path / "clip.npy"], tmp_path / "c", ImportOptions(), **QUIET)
    corpus = Corpus(tmp_path / "c")
    rec = corpus.records[0]
    bs = corpus.load_blendshapes(rec)
    assert rec.frames == 50 == bs.shape[0]  # last frame at 59/30 s -> grid frames 0..49
    check_model51(bs)
    assert corpus.load_audio(rec).size == 50 * 640


def test_emotalk_bad_input(tmp_path):
    np.save(tmp_path / "wide.npy", np.zeros((5, 51), np.float32))
    with pytest.raises(CaptureImportError, match=r"wide\.npy: 51 columns, but order alphabetical52 has 52 names; pass --order"):
        read_emotalk_npy(tmp_path / "wide.npy")
    assert read_emotalk_npy(tmp_path / "wide.npy", order_name="alphabetical51").values.shape == (5, 51)
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(CaptureImportError, match="unpickling"):
        read_emotalk_npy(tmp_path / "obj.npy")
    np.savez(tmp_path / "arch.npz", x=np.zeros((2, 52)))
    with pytest.raises(CaptureImportError, match=r"an \.npz archive"):
        read_emotalk_npy(tmp_path / "arch.npz")
    arr = np.full((6, 52), 0.2, np.float32)
    col = order("alphabetical52").index("eyeLookDownRight")
    arr[2, col] = np.inf
    np.save(tmp_path / "inf.npy", arr)
    with pytest.raises(CaptureImportError, match=r"1 bad row \(row 2\); first, row 2: eyeLookDownRight is inf"):
        read_emotalk_npy(tmp_path / "inf.npy")
    assert read_emotalk_npy(tmp_path / "inf.npy", skip_bad_rows=True).values.shape == (5, 52)
    arr[2, col] = 100.0  # a 0..100 scale
    np.save(tmp_path / "scale.npy", arr)
    with pytest.raises(CaptureImportError, match=r"row 2: eyeLookDownRight is 100, outside the accepted range"):
        read_emotalk_npy(tmp_path / "scale.npy")
    with pytest.raises(CaptureImportError, match="not a known order"):
        read_emotalk_npy(tmp_path / "scale.npy", order_name="random")


# ---- Audio2Face -------------------------------------------------------------------------------------

def write_a2f(path, n=31, fps=30, names=None, track="C:\\Users\\me\\a2f\\speech.wav", **override):
    names = names or list(reversed(APPLE_52))
    weights = [[channel_curve(nm, k / fps) for nm in names] for k in range(n)]
    data = {"exportFps": fps, "trackPath": track, "numPoses": len(names), "numFrames": n,
            "facsNames": names, "weightMat": weights, "joints": [], "rotations": [], "translations": []}
    data.update(override)
    path.write_text(json.dumps(data))
    return path


def test_audio2face_known_values_and_trackpath_audio(tmp_path):
    write_a2f(tmp_path / "speech_bsweight.json")
    write_wav(tmp_path / "speech.wav", 1.1)  # named by trackPath (a Windows path on the A2F machine)
    import_captures("audio2face", [tmp_path], tmp_path / "c", ImportOptions(), **QUIET)
    corpus = Corpus(tmp_path / "c")
    rec = corpus.records[0]
    assert rec.extra["audio_source"].endswith("speech.wav") and rec.extra["source_fps"] == 30
    bs = corpus.load_blendshapes(rec)
    assert bs.shape == (26, 51)
    check_model51(bs)
    assert corpus.load_audio(rec).size == 26 * 640


def test_audio2face_counts_checked_against_the_data(tmp_path):
    with pytest.raises(CaptureImportError, match="'numFrames' is 40 but weightMat has 31 rows"):
        read_audio2face_json(write_a2f(tmp_path / "a.json", numFrames=40))
    with pytest.raises(CaptureImportError, match="'numPoses' is 51 but facsNames has 52 names"):
        read_audio2face_json(write_a2f(tmp_path / "b.json", numPoses=51))
    with pytest.raises(CaptureImportError, match="missing field.*exportFps"):
        path = write_a2f(tmp_path / "c.json")
        data = json.loads(path.read_text())
        del data["exportFps"]
        path.write_text(json.dumps(data))
        read_audio2face_json(path)
    with pytest.raises(CaptureImportError, match="'exportFps' is 0"):
        read_audio2face_json(write_a2f(tmp_path / "d.json", exportFps=0))
    path = write_a2f(tmp_path / "e.json", n=5)
    data = json.loads(path.read_text())
    data["weightMat"][1] = data["weightMat"][1][:10]
    path.write_text(json.dumps(data))
    with pytest.raises(CaptureImportError, match=r"weightMat\[1\]: 10 values, expected 52"):
        read_audio2face_json(path)
    cap = read_audio2face_json(path, skip_bad_rows=True)
    np.testing.assert_allclose(cap.times, [0, 2 / 30, 3 / 30, 4 / 30])  # the dropped frame's slot stays empty
