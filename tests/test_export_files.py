"""ARKit JSON, Audio2Face JSON, .npy/.npz, the format registry, input validation and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from emodiffusion.blendshapes import APPLE_52, LIVE_LINK_ROTATIONS, MODEL_51, BlendshapeNameError
from emodiffusion.cli.export import export_command
from emodiffusion.export import FORMATS, ExportError, export_animation, format_for_path, read_animation, resample_linear
from emodiffusion.fileio import OutputExistsError


def _animation(frames=40, seed=0):
    rng = np.random.default_rng(seed)
    values = rng.uniform(0.0, 1.0, size=(frames, 51)).astype(np.float32)
    values[:, MODEL_51.index("jawOpen")] = np.linspace(0.0, 1.0, frames)
    return values


def test_arkit_json_layout_and_round_trip(tmp_path):
    values = _animation()
    rot = np.random.default_rng(1).normal(0, 0.1, size=(len(values), 9)).astype(np.float32)
    out = tmp_path / "a.json"
    result = export_animation(values, 25, out, "arkit-json", rotations=rot)
    doc = json.loads(out.read_text())
    assert doc["names"] == list(MODEL_51) and doc["fps"] == 25.0
    assert len(doc["frames"]) == 40 and all(len(f) == 51 for f in doc["frames"])
    assert doc["rotationNames"] == list(LIVE_LINK_ROTATIONS)
    assert result.frames == 40 and result.format == "arkit-json"
    back = read_animation(out)
    np.testing.assert_allclose(back.values, values, atol=1e-6)
    np.testing.assert_allclose(back.rotations, rot, atol=1e-6)
    assert back.fps == 25.0


def test_arkit_json_reader_maps_by_name_in_any_casing(tmp_path):
    values = _animation(5)
    names = [n.upper() for n in reversed(MODEL_51)]
    doc = {"names": names, "fps": 30, "frames": values[:, ::-1].tolist()}
    (tmp_path / "x.json").write_text(json.dumps(doc))
    back = read_animation(tmp_path / "x.json")
    np.testing.assert_allclose(back.values, values, atol=1e-6)
    assert back.fps == 30


def test_audio2face_json_layout(tmp_path):
    values = _animation(12)
    out = tmp_path / "a2f.json"
    result = export_animation(values, 30, out, "audio2face-json", track_path="speech.wav")
    doc = json.loads(out.read_text())
    assert set(doc) == {"exportFps", "trackPath", "numPoses", "numFrames", "facsNames", "weightMat"}
    assert doc["exportFps"] == 30 and doc["trackPath"] == "speech.wav"
    assert doc["numFrames"] == 12 and doc["numPoses"] == 52 and doc["facsNames"] == list(APPLE_52)
    w = np.array(doc["weightMat"])
    assert w.shape == (12, 52)                                     # weightMat[frame][pose]
    jaw = APPLE_52.index("jawOpen")
    np.testing.assert_allclose(w[:, jaw], values[:, MODEL_51.index("jawOpen")], atol=1e-6)
    assert np.all(w[:, APPLE_52.index("tongueOut")] == 0)
    assert any("tongueOut" in n for n in result.notes)
    np.testing.assert_allclose(read_animation(out).values, values, atol=1e-6)


def test_audio2face_reader_checks_counts(tmp_path):
    doc = {"exportFps": 30, "trackPath": "", "numPoses": 52, "numFrames": 3, "facsNames": list(APPLE_52),
           "weightMat": np.zeros((2, 52)).tolist()}
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(ExportError, match="numFrames is 3 but the data has 2"):
        read_animation(tmp_path / "bad.json")


def test_npy_and_npz(tmp_path):
    values = _animation()
    export_animation(values, 25, tmp_path / "a.npy")
    arr = np.load(tmp_path / "a.npy", allow_pickle=False)
    assert arr.shape == (40, 51) and arr.dtype == np.float32
    np.testing.assert_array_equal(arr, values)
    rot = np.ones((40, 9), np.float32)
    export_animation(values, 30, tmp_path / "a.npz", rotations=rot)
    with np.load(tmp_path / "a.npz", allow_pickle=False) as z:
        assert list(z["names"]) == list(MODEL_51) and float(z["fps"]) == 30.0
        np.testing.assert_array_equal(z["values"], values)
        np.testing.assert_array_equal(z["rotations"], rot)
    back = read_animation(tmp_path / "a.npz")
    assert back.fps == 30.0 and back.rotations.shape == (40, 9)
    assert read_animation(tmp_path / "a.npy", fps=50).fps == 50.0


def test_format_registry_and_suffixes():
    assert set(FORMATS) == {"arkit-json", "audio2face-json", "npy", "npz", "livelinkface-csv", "glb"}
    assert format_for_path("x.CSV") == "livelinkface-csv" and format_for_path("x.glb") == "glb"
    assert format_for_path("x.json") == "arkit-json"     # the project's own; a2f by --format
    with pytest.raises(ExportError, match="cannot tell the format"):
        format_for_path("x.fbx")


@pytest.mark.parametrize("fmt,suffix", [("arkit-json", ".json"), ("audio2face-json", ".json"), ("npy", ".npy"),
                                        ("npz", ".npz"), ("livelinkface-csv", ".csv"), ("glb", ".glb")])
def test_every_format_refuses_to_overwrite_unless_asked(tmp_path, fmt, suffix):
    out = tmp_path / f"out{suffix}"
    out.write_bytes(b"precious")
    with pytest.raises(OutputExistsError):
        export_animation(_animation(10), 25, out, fmt)
    assert out.read_bytes() == b"precious"
    export_animation(_animation(10), 25, out, fmt, overwrite=True)
    assert out.read_bytes() != b"precious"
    assert [p.name for p in tmp_path.iterdir()] == [out.name]      # no temporary left behind


@pytest.mark.parametrize("bad,message", [
    (np.zeros((10, 52)), r"shape \[frames, 51\]"),
    (np.zeros((0, 51)), "no frames"),
    (np.zeros(51), r"shape \[frames, 51\]"),
])
def test_bad_shapes_are_refused(tmp_path, bad, message):
    with pytest.raises(ExportError, match=message):
        export_animation(bad, 25, tmp_path / "x.npy")


def test_nan_and_out_of_range_are_refused_not_clipped(tmp_path):
    values = _animation(10)
    values[3, MODEL_51.index("browInnerUp")] = np.nan
    with pytest.raises(ExportError, match="frame 3, channel browInnerUp"):
        export_animation(values, 25, tmp_path / "x.npy")
    values[3, MODEL_51.index("browInnerUp")] = 1.5
    with pytest.raises(ExportError, match="outside"):
        export_animation(values, 25, tmp_path / "x.npy")
    assert not (tmp_path / "x.npy").exists()
    export_animation(values, 25, tmp_path / "x.npy", clip=True)          # explicit clamping
    assert np.load(tmp_path / "x.npy").max() == 1.0
    values[3, MODEL_51.index("browInnerUp")] = 1.05                      # within the tolerance: kept as is
    export_animation(values, 25, tmp_path / "y.npy")
    assert np.load(tmp_path / "y.npy")[3, MODEL_51.index("browInnerUp")] == np.float32(1.05)


def test_unknown_format_option_and_fps_are_refused(tmp_path):
    with pytest.raises(ExportError, match="unknown export format"):
        export_animation(_animation(5), 25, tmp_path / "x.bin", "fbx")
    with pytest.raises(ExportError, match="unknown option"):
        export_animation(_animation(5), 25, tmp_path / "x.npy", "npy", head="x.glb")
    with pytest.raises(ExportError, match="fps"):
        export_animation(_animation(5), 0, tmp_path / "x.npy")
    with pytest.raises(ExportError, match="rotations"):
        export_animation(_animation(5), 25, tmp_path / "x.npz", rotations=np.zeros((4, 9)))


def test_unknown_names_in_input_are_refused(tmp_path):
    doc = {"names": ["jawOpen", "smileHuge"], "fps": 25, "frames": [[0.1, 0.2]]}
    (tmp_path / "x.json").write_text(json.dumps(doc))
    with pytest.raises(BlendshapeNameError, match="smileHuge"):
        read_animation(tmp_path / "x.json")
    (tmp_path / "y.json").write_text(json.dumps({"names": list(MODEL_51), "fps": 25, "frames": [[0.0] * 50]}))
    with pytest.raises(ExportError, match=r"frames\[0\]: expected 51 numbers, got 50"):
        read_animation(tmp_path / "y.json")


def test_resample_linear_hits_the_grid():
    t = np.arange(26) / 25.0
    curve = np.stack([2 * t, t**2], axis=1)
    out = resample_linear(curve, 25, 60)
    assert len(out) == 61                                    # 0 .. 1 s inclusive at 60 fps
    np.testing.assert_allclose(out[:, 0], 2 * np.arange(61) / 60, atol=1e-12)   # linear: exact
    err = np.abs(out[:, 1] - (np.arange(61) / 60) ** 2).max()
    assert err <= (1 / 25) ** 2 / 4 + 1e-12          # the bound of linear interpolation of t**2
    # 50 frames (0 .. 1.96 s) at 60 fps: the grid reaches past 1.96 s, holding the last value.
    out = resample_linear(np.arange(50.0)[:, None], 25, 60)
    assert len(out) == 119 and (len(out) - 1) / 60 >= 49 / 25 > (len(out) - 2) / 60
    assert out[-1, 0] == 49.0 and out[-2, 0] < 49.0


def _cli():
    from emodiffusion.cli.common import guard

    app = typer.Typer()
    app.command()(guard(export_command))   # with the error boundary every command gets
    return app


def test_cli_converts_npy_to_every_format(tmp_path):
    values = _animation(30)
    np.save(tmp_path / "clip.npy", values)
    runner = CliRunner()
    for fmt, name in [("arkit-json", "a.json"), ("audio2face-json", "b.json"), ("npz", "c.npz"),
                      ("livelinkface-csv", "d.csv"), ("glb", "e.glb")]:
        res = runner.invoke(_cli(), [str(tmp_path / "clip.npy"), "--format", fmt, "-o", str(tmp_path / name)])
        assert res.exit_code == 0, res.output
        assert (tmp_path / name).stat().st_size > 0
    back = read_animation(tmp_path / "a.json")
    np.testing.assert_allclose(back.values, values, atol=1e-6)
    # An existing output is refused without --force, replaced with it.
    res = runner.invoke(_cli(), [str(tmp_path / "clip.npy"), "-f", "npz", "-o", str(tmp_path / "c.npz")])
    assert res.exit_code == 2 and "already exists; pass --force" in res.output
    res = runner.invoke(_cli(), [str(tmp_path / "clip.npy"), "-f", "npz", "-o", str(tmp_path / "c.npz"), "--force"])
    assert res.exit_code == 0


def test_cli_errors_are_clear(tmp_path):
    np.save(tmp_path / "wide.npy", np.zeros((5, 52), np.float32))
    runner = CliRunner()
    res = runner.invoke(_cli(), [str(tmp_path / "wide.npy"), "-o", str(tmp_path / "x.csv")])
    assert res.exit_code == 2 and "wide.npy" in res.output and "51" in res.output
    np.save(tmp_path / "ok.npy", np.zeros((5, 51), np.float32))
    res = runner.invoke(_cli(), [str(tmp_path / "ok.npy"), "-o", str(tmp_path / "x.fbx")])
    assert res.exit_code == 2 and "--format" in res.output
    res = runner.invoke(_cli(), [str(tmp_path / "ok.npy"), "-o", str(tmp_path / "x.npy"), "--head", "h.glb"])
    assert res.exit_code == 2 and "--head applies to --format glb only" in res.output
