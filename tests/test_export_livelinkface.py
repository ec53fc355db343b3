"""Live Link Face CSV export: the app's exact layout, and a round trip through the project's importer."""

from __future__ import annotations

import re

import numpy as np
import pytest

from emodiffusion.blendshapes import LIVE_LINK_ROTATIONS, MODEL_51, ORDERS
from emodiffusion.export import export_animation
from emodiffusion.export.livelinkface_csv import HEADER, format_timecode

VALUE = re.compile(r"^-?\d+\.\d{10}$")
TIMECODE = re.compile(r"^\d{2}:\d{2}:\d{2}:\d{2}\.\d{3}$")


def _smooth_animation(frames=50, fps=25.0):
    t = np.arange(frames)[:, None] / fps
    phase = np.arange(51)[None, :] * 0.37
    return (0.5 + 0.4 * np.sin(2 * np.pi * 0.8 * t + phase)).astype(np.float32)


def _interpolation_bound(v, fps_in, fps_out):
    """Largest error of resampling piecewise-linear curves fps_in -> fps_out -> fps_in, per frame.

    A frame between two fps_out samples is missed by at most its slope change times
    (gap / 4); the last frame may also sit under a held final sample (less than one frame).
    """
    v = np.asarray(v, dtype=np.float64)
    bound = np.zeros_like(v)
    bound[1:-1] = np.abs(v[2:] - 2 * v[1:-1] + v[:-2]) * fps_in / (4 * fps_out)
    bound[-1] = np.abs(v[-1] - v[-2])
    return bound + 1e-6


def _rows(path):
    lines = path.read_text().splitlines()
    return lines[0], [line.split(",") for line in lines[1:]]


#: The first line of a real take (livelinkface-speech/testset.csv, the newer app), copied by hand:
#: the exporter must write exactly this, whatever its own constants say.
REAL_HEADER = (
    "Timecode,BlendshapeCount,EyeBlinkLeft,EyeLookDownLeft,EyeLookInLeft,EyeLookOutLeft,"
    "EyeLookUpLeft,EyeSquintLeft,EyeWideLeft,EyeBlinkRight,EyeLookDownRight,EyeLookInRight,"
    "EyeLookOutRight,EyeLookUpRight,EyeSquintRight,EyeWideRight,JawForward,JawRight,JawLeft,"
    "JawOpen,MouthClose,MouthFunnel,MouthPucker,MouthRight,MouthLeft,MouthSmileLeft,"
    "MouthSmileRight,MouthFrownLeft,MouthFrownRight,MouthDimpleLeft,MouthDimpleRight,"
    "MouthStretchLeft,MouthStretchRight,MouthRollLower,MouthRollUpper,MouthShrugLower,"
    "MouthShrugUpper,MouthPressLeft,MouthPressRight,MouthLowerDownLeft,MouthLowerDownRight,"
    "MouthUpperUpLeft,MouthUpperUpRight,BrowDownLeft,BrowDownRight,BrowInnerUp,BrowOuterUpLeft,"
    "BrowOuterUpRight,CheekPuff,CheekSquintLeft,CheekSquintRight,NoseSneerLeft,NoseSneerRight,"
    "TongueOut,HeadYaw,HeadPitch,HeadRoll,LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,"
    "RightEyePitch,RightEyeRoll"
)
#: An older take (livelinkface-takes/S07-001.csv) spells the count column BlendShapeCount.
OLDER_HEADER = REAL_HEADER.replace("BlendshapeCount", "BlendShapeCount")


def test_header_is_the_literal_one_of_a_real_take(tmp_path):
    """Compared with a literal, not with the exporter's own constant (issue 10): swapping
    BrowDownLeft/BrowDownRight in blendshapes.ORDERS["livelinkface"] fails here."""
    assert len(REAL_HEADER.split(",")) == 63
    out = tmp_path / "take.csv"
    export_animation(_smooth_animation(10), 25, out)
    assert out.read_text().splitlines()[0] == REAL_HEADER


@pytest.mark.parametrize("header", [REAL_HEADER, OLDER_HEADER], ids=["BlendshapeCount", "BlendShapeCount"])
def test_both_spellings_of_the_count_column_are_read(tmp_path, header):
    from emodiffusion.export import read_animation

    row = ["10:13:39:01.000", "61"] + ["0.0000000000"] * 61
    cols = header.split(",")
    row[cols.index("BrowDownLeft")] = "0.2500000000"
    lines = [header] + [",".join([f"10:13:39:{k:02d}.000"] + row[1:]) for k in range(1, 4)]
    (tmp_path / "t.csv").write_text("\n".join(lines) + "\n")
    anim = read_animation(tmp_path / "t.csv")
    assert anim.frames == 3 and anim.values[0, MODEL_51.index("browDownLeft")] == 0.25
    assert anim.values[0, MODEL_51.index("browDownRight")] == 0.0
    assert anim.timecodes == ("10:13:39:01.000", "10:13:39:02.000", "10:13:39:03.000")


def test_header_is_the_apps(tmp_path):
    out = tmp_path / "take.csv"
    export_animation(_smooth_animation(10), 25, out)
    header, rows = _rows(out)
    cols = header.split(",")
    assert len(cols) == 63
    assert cols[:2] == ["Timecode", "BlendshapeCount"]
    assert cols[2:54] == list(ORDERS["livelinkface"]) and cols[54:] == list(LIVE_LINK_ROTATIONS)
    assert cols.index("JawRight") < cols.index("JawLeft") and cols.index("MouthRight") < cols.index("MouthLeft")
    assert all(c[:1].isupper() for c in cols)


def test_header_matches_a_real_take(shared_dir, tmp_path):
    real = (shared_dir / "data/real/livelinkface-speech/testset.csv").read_text().splitlines()[0]
    assert HEADER == real
    out = tmp_path / "take.csv"
    export_animation(_smooth_animation(10), 25, out)
    assert out.read_text().splitlines()[0] == real


def test_rows_count_values_and_timecodes(tmp_path):
    values = _smooth_animation(50)
    values[:, MODEL_51.index("jawOpen")] = 0.25
    out = tmp_path / "take.csv"
    result = export_animation(values, 25, out)
    assert result.fps == 60.0
    _, rows = _rows(out)
    assert len(rows) == 119                         # 1.96 s at 60 fps, covering the last frame
    assert all(len(r) == 63 for r in rows)
    assert all(r[1] == "61" for r in rows)
    assert all(TIMECODE.match(r[0]) for r in rows)
    assert all(VALUE.match(v) for r in rows for v in r[2:])
    assert [r[0] for r in rows[:2]] == ["00:00:00:00.000", "00:00:00:01.000"]
    assert rows[59][0] == "00:00:00:59.000" and rows[60][0] == "00:00:01:00.000"
    cols = HEADER.split(",")
    assert all(float(r[cols.index("TongueOut")]) == 0.0 for r in rows)
    assert all(float(r[cols.index("JawOpen")]) == 0.25 for r in rows)
    assert all(float(r[cols.index("HeadYaw")]) == 0.0 for r in rows)


def test_timecode_fraction_is_of_a_frame_and_start_is_honoured(tmp_path):
    assert format_timecode(61, 60, fraction=0.5) == "00:00:01:01.500"
    assert format_timecode(30 * 3600, 30) == "01:00:00:00.000"
    out = tmp_path / "take.csv"
    export_animation(_smooth_animation(5), 25, out, out_fps=30, timecode_start="10:13:39:01")
    _, rows = _rows(out)
    assert [r[0] for r in rows[:3]] == ["10:13:39:01.000", "10:13:39:02.000", "10:13:39:03.000"]
    with pytest.raises(ValueError, match="hh:mm:ss:ff"):
        export_animation(_smooth_animation(5), 25, tmp_path / "b.csv", timecode_start="10:13")
    with pytest.raises(ValueError, match="whole number of frames a second"):
        export_animation(_smooth_animation(5), 25, tmp_path / "c.csv", out_fps=24.5)


@pytest.mark.parametrize("out_fps", [60, 30])
def test_round_trip_through_the_importer(tmp_path, out_fps):
    from emodiffusion.data.importers.livelinkface import read_livelinkface_csv

    values = _smooth_animation(50)
    rot = (0.1 * np.sin(np.arange(50)[:, None] / 25.0 * 3 + np.arange(9))).astype(np.float32)
    out = tmp_path / "MySlate_1_iPhone.csv"
    export_animation(values, 25, out, out_fps=out_fps, rotations=rot)
    take = read_livelinkface_csv(out, fps=out_fps)
    assert take.fps == out_fps and not take.bad_rows
    back, back_rot = take.to_grid(25)
    assert back.shape == values.shape
    # Back on the 25 fps frames: only the interpolation error of 25 -> out_fps -> 25 remains.
    assert np.all(np.abs(back - values) <= _interpolation_bound(values, 25, out_fps))
    assert np.abs(back[:-1] - values[:-1]).max() < 0.005        # (the last frame may sit under a hold)
    # Frames whose time falls on the out_fps grid come back exactly (to the 10 written decimals).
    exact = [k for k in range(50) if (k * out_fps) % 25 == 0]
    np.testing.assert_allclose(back[exact], values[exact], atol=1e-6)
    assert np.all(np.abs(back_rot - rot) <= _interpolation_bound(rot, 25, out_fps))


def test_sixty_fps_take_is_detected_as_sixty(tmp_path):
    from emodiffusion.data.importers.livelinkface import read_livelinkface_csv

    out = tmp_path / "take.csv"
    export_animation(_smooth_animation(50), 25, out)
    assert read_livelinkface_csv(out).fps == 60          # frame numbers above 30 show the rate


def _real_take(shared_dir):
    return shared_dir / "data/real/livelinkface-speech/testset.csv"


def _compare_with_the_real_take(real, written, atol):
    """Row by row: the same timecodes and count, the values within ``atol`` (TongueOut: written 0)."""
    header, real_rows = _rows(real)
    again_header, rows = _rows(written)
    assert again_header == header == REAL_HEADER
    assert len(rows) == len(real_rows) == 1218
    tongue = header.split(",").index("TongueOut")
    assert [r[0] for r in rows] == [r[0] for r in real_rows]          # 10:13:39:01.936 ... kept
    assert all(r[1] == "61" for r in rows)
    a = np.array([[float(v) for v in r[2:]] for r in real_rows])
    b = np.array([[float(v) for v in r[2:]] for r in rows])
    keep = [c for c in range(61) if c != tongue - 2]
    assert np.abs(a[:, keep] - b[:, keep]).max() <= atol
    assert np.all(b[:, tongue - 2] == 0.0)


def test_real_take_round_trips_csv_to_csv(shared_dir, tmp_path):
    """The real 60 fps take keeps its rate, values (to the 10 printed decimals) and timecodes
    (before: resampled through 25 fps, EyeBlinkLeft 0.74 -> 0.65, timecodes from 00:00:00:00)."""
    from emodiffusion.export import read_animation, write_animation

    anim = read_animation(_real_take(shared_dir))
    assert anim.fps == 60.0 and anim.frames == 1218 and anim.rotations.shape == (1218, 9)
    write_animation(anim, tmp_path / "again.csv")
    _compare_with_the_real_take(_real_take(shared_dir), tmp_path / "again.csv", atol=0.0)


def test_real_take_round_trips_csv_to_json_to_csv(shared_dir, tmp_path):
    from typer.testing import CliRunner

    from emodiffusion.cli import app

    for src, dst in ((_real_take(shared_dir), tmp_path / "take.json"), (tmp_path / "take.json", tmp_path / "b.csv")):
        r = CliRunner().invoke(app, ["export", str(src), "-o", str(dst)])
        assert r.exit_code == 0 and "at 60 fps" in r.output, r.output
    # the JSON prints 6 decimals: within half of its last digit (plus float32's share)
    _compare_with_the_real_take(_real_take(shared_dir), tmp_path / "b.csv", atol=5e-7 + 1e-8)


def test_a_take_that_steps_by_two_is_thirty_samples_a_second(shared_dir, tmp_path):
    """livelinkface-takes: 60 fps timecodes stepping by 2 (30 samples a second), with two samples
    lost on the way (steps of 4): put on an even 30 fps grid from the take's first timecode."""
    from emodiffusion.export import read_animation, write_animation

    real = shared_dir / "data/real/livelinkface-takes/S07-001.csv"
    anim = read_animation(real)
    assert anim.fps == 30.0 and anim.timecode_fps == 60.0
    assert "2 uneven step(s) between rows" in anim.notes[0]       # said, not hidden
    write_animation(anim, tmp_path / "s07.csv")
    header, rows = _rows(tmp_path / "s07.csv")
    _, real_rows = _rows(real)
    assert header == REAL_HEADER                                  # the newer spelling is written
    assert len(real_rows) < len(rows) <= len(real_rows) + 2       # the two lost samples, interpolated
    assert rows[0][:3] == real_rows[0][:3] and rows[-1][0][:8] == real_rows[-1][0][:8]
    assert [r[0][9:11] for r in rows[:4]] == ["47", "49", "51", "53"]
