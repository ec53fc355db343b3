"""Live Link Face CSV export: the app's exact layout, and a round trip through the project's importer."""

from __future__ import annotations

import re

import numpy as np
import pytest

from emodiffusion.blendshapes import LIVE_LINK_ROTATIONS, MODEL_51, ORDERS
from emodiffusion.export import ExportError, export_animation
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
    with pytest.raises(ExportError, match="30, 60"):
        export_animation(_smooth_animation(5), 25, tmp_path / "c.csv", out_fps=24)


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


def test_real_take_converts_to_every_format_and_back(shared_dir, tmp_path):
    from emodiffusion.export import read_animation

    anim = read_animation(shared_dir / "data/real/livelinkface-speech/testset.csv")
    assert anim.fps == 25.0 and anim.values.shape[1] == 51 and anim.rotations.shape[1] == 9
    out = tmp_path / "again.csv"
    export_animation(anim.values, anim.fps, out, rotations=anim.rotations)
    again = read_animation(out)
    assert len(again.values) == len(anim.values)
    assert np.all(np.abs(again.values - anim.values) <= _interpolation_bound(anim.values, 25, 60))
    assert np.all(np.abs(again.rotations - anim.rotations) <= _interpolation_bound(anim.rotations, 25, 60))
    jaw = MODEL_51.index("jawOpen")
    assert np.corrcoef(again.values[:, jaw], anim.values[:, jaw])[0, 1] > 0.99
