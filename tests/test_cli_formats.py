"""One vocabulary of formats and options across commands; every command reads every format it writes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from typer.testing import CliRunner

from emodiffusion.blendshapes import MODEL_51
from emodiffusion.cli import app
from emodiffusion.cli.common import FORMAT_ALIASES, format_name
from emodiffusion.export import export_animation, read_animation

WRITTEN = {"npy": "a.npy", "npz": "a.npz", "arkit-json": "a.json", "audio2face-json": "a2f.json",
           "livelinkface-csv": "a.csv", "glb": "a.glb"}


def _values(frames=40, fps=30.0):
    t = np.arange(frames)[:, None] / fps
    return (0.5 + 0.4 * np.sin(2 * np.pi * 0.7 * t + np.arange(51)[None, :] * 0.3)).astype(np.float32)


@pytest.fixture()
def every_format(tmp_path):
    """The same 30 fps animation written in each format the project writes."""
    values = _values()
    for fmt, name in WRITTEN.items():
        export_animation(values, 30, tmp_path / name, fmt)
    return tmp_path, values


def test_short_and_long_format_names_and_suffixes():
    for short, long in FORMAT_ALIASES.items():
        assert format_name(short) == long and format_name(long) == long and format_name(short.upper()) == long
    assert format_name(None, Path("x.json")) == "arkit-json"
    assert format_name(None, Path("x.glb")) == "glb"
    with pytest.raises(ValueError, match=r"csv\|livelinkface-csv, json\|arkit-json, a2f\|audio2face-json"):
        format_name("fbx")


@pytest.mark.parametrize("fmt", sorted(WRITTEN))
def test_every_format_is_read_back_at_its_own_rate(every_format, fmt):
    folder, values = every_format
    anim = read_animation(folder / WRITTEN[fmt], fps=30 if fmt == "npy" else None)
    assert anim.fps == 30.0 and anim.values.shape == values.shape
    np.testing.assert_allclose(anim.values, values, atol=1e-6)


@pytest.mark.parametrize("fmt", sorted(WRITTEN))
def test_export_and_view_accept_every_format(every_format, fmt):
    from emodiffusion.serve.inputs import load_animation

    folder, values = every_format
    src = folder / WRITTEN[fmt]
    extra = ["--in-fps", "30"] if fmt == "npy" else []
    for short in FORMAT_ALIASES:                          # every short name, into every format
        out = folder / f"out-{fmt}-{short}{'.json' if short == 'a2f' else '.' + short}"
        r = CliRunner().invoke(app, ["export", str(src), "-o", str(out), "--format", short, *extra])
        assert r.exit_code == 0, r.output
        assert "at 30 fps" in r.output                    # kept: 30 is a Live Link Face rate too
    served = load_animation(src, npy_fps=30)
    assert served.kind in ("arkit-json", "glb")


def test_render_reads_a_glb_at_its_own_rate(every_format):
    folder, _ = every_format
    r = CliRunner().invoke(app, ["render", str(folder / "a.glb"), "-o", str(folder / "v.mp4"), "--size", "16",
                                 "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert "40 frames at 30 fps" in r.output


def test_a_glb_on_a_head_without_the_targets_is_refused(tmp_path):
    from emodiffusion.export.gltf import GlbBuilder

    b = GlbBuilder()
    b.doc.update(nodes=[{"mesh": 0}], meshes=[{"primitives": [], "extras": {"targetNames": ["jawOpen"]}}])
    b.add_weights_animation("a", 25, [([0], np.zeros((3, 1), np.float32))])
    (tmp_path / "x.glb").write_bytes(b.to_glb())
    with pytest.raises(ValueError, match="no morph target for 50 of the 51 channels"):
        read_animation(tmp_path / "x.glb")


def _speech(path, seconds=3.0):
    t = np.arange(int(16000 * seconds)) / 16000
    sf.write(path, (0.3 * np.sin(2 * np.pi * 180 * t) * (np.sin(2 * np.pi * 3 * t) > 0)).astype(np.float32), 16000)
    return path


@pytest.fixture(scope="module")
def speech(tmp_path_factory):
    return _speech(tmp_path_factory.mktemp("speech") / "es.wav")


def _animate(*args):
    return CliRunner().invoke(app, ["animate", *map(str, args), "--steps", "2"])


def test_animate_takes_the_format_from_the_suffix(speech, tmp_path):
    for name in ("x.json", "x.glb", "x.npz"):
        r = _animate(speech, "-o", tmp_path / name)
        assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "x.json").read_text())["names"] == list(MODEL_51)
    assert (tmp_path / "x.glb").read_bytes()[:4] == b"glTF"
    assert read_animation(tmp_path / "x.npz").fps == 25.0
    assert read_animation(tmp_path / "x.glb").frames == read_animation(tmp_path / "x.json").frames == 75


def test_animate_csv_at_25_fps_and_audio2face_track_path(speech, tmp_path):
    r = _animate(speech, "-o", tmp_path / "x.csv", "--fps", "25")
    assert r.exit_code == 0 and "75 frames at 25 fps" in r.output, r.output
    lines = (tmp_path / "x.csv").read_text().splitlines()
    assert lines[26].startswith("00:00:01:00.000") and lines[25].startswith("00:00:00:24.000")  # [0]: header
    assert read_animation(tmp_path / "x.csv").fps == 25.0     # three seconds: the frame numbers tell
    r = _animate(speech, "-o", tmp_path / "y.json", "--format", "a2f", "--track-path", "speech/es.wav")
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "y.json").read_text())["trackPath"] == "speech/es.wav"
    r = _animate(speech, "-o", tmp_path / "z.json", "--format", "a2f")
    assert json.loads((tmp_path / "z.json").read_text())["trackPath"] == str(speech)


def test_animate_a_batch_with_a_shared_stem_and_skip_existing(speech, tmp_path):
    import shutil

    mp3 = tmp_path / "in" / "es.mp3"
    mp3.parent.mkdir()
    shutil.copy(speech, tmp_path / "in" / "es.wav")
    sf.write(mp3, sf.read(speech)[0], 16000)
    out = tmp_path / "out"
    r = _animate(tmp_path / "in" / "es.wav", mp3, "-o", out)
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == ["es_mp3.csv", "es_wav.csv"]
    r = _animate(tmp_path / "in" / "es.wav", mp3, "-o", out)
    assert r.exit_code == 2 and "pass --force" in r.output and "overwrite" not in r.output
    (out / "es_mp3.csv").unlink()
    before = (out / "es_wav.csv").read_bytes()
    r = _animate(tmp_path / "in" / "es.wav", mp3, "-o", out, "--skip-existing")
    assert r.exit_code == 0 and "skipped" in r.output, r.output
    assert (out / "es_mp3.csv").exists() and (out / "es_wav.csv").read_bytes() == before


def test_emotion_help_lists_the_nine_emotions():
    from emodiffusion.emotions import EMOTIONS

    r = CliRunner().invoke(app, ["animate", "--help"], terminal_width=400)
    text = " ".join(r.output.split())
    assert all(e in text for e in EMOTIONS) and len(EMOTIONS) == 9
