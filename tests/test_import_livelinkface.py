"""Live Link Face CSV reader: generated takes with known values, and every kind of bad input."""

from __future__ import annotations

import numpy as np
import pytest

from emodiffusion.blendshapes import APPLE_52, LIVE_LINK_ROTATIONS, MODEL_51, canonical, order
from emodiffusion.data.importers import CaptureImportError, read_livelinkface_csv
from emodiffusion.data.importers.livelinkface import parse_timecode, select_takes

LLF_NAMES = list(order("livelinkface"))  # PascalCase, the app's column order


def timecodes(n, fps=60, step=1, start_s=36000, first_frame=0, frac="250"):
    """n timecodes hh:mm:ss:ff.fff, frame numbers advancing by ``step``."""
    out = []
    for k in range(n):
        total = first_frame + k * step
        sec, ff = divmod(total, fps)
        h, rem = divmod(start_s + sec, 3600)
        m, s = divmod(rem, 60)
        out.append(f"{h % 24:02d}:{m:02d}:{s:02d}:{ff:02d}.{frac}")
    return out


def ramp_values(n, fps=60.0, step=1):
    """Apple-order values a_j + b_j * t: distinct per channel, linear in time (so linear
    interpolation reproduces them exactly)."""
    t = np.arange(n) * step / fps
    a = np.arange(52) / 100.0
    b = np.linspace(0.01, 0.05, 52)
    return a + b * t[:, None], a, b


def write_take(path, values, tcs, *, rotations=True, count_name="BlendshapeCount", permute=None,
               extra_lines=(), count_value=None):
    columns = ["Timecode", count_name] + LLF_NAMES + (list(LIVE_LINK_ROTATIONS) if rotations else [])
    n_values = 52 + (9 if rotations else 0)
    rows = []
    for k, tc in enumerate(tcs):
        by_name = {"Timecode": tc, count_name: str(n_values if count_value is None else count_value)}
        for p in LLF_NAMES:
            by_name[p] = f"{values[k, APPLE_52.index(canonical(p))]:.10f}"
        if rotations:
            for j, r in enumerate(LIVE_LINK_ROTATIONS):
                by_name[r] = f"{0.01 * j + 0.001 * k:.10f}"
        rows.append(by_name)
    if permute is not None:
        columns = [columns[i] for i in permute]
    lines = [",".join(columns)] + [",".join(r[c] for c in columns) for r in rows]
    for lineno, text in extra_lines:  # (1-based line number, raw text) inserted as given
        lines.insert(lineno - 1, text)
    path.write_text("\n".join(lines) + "\n")
    return path


def test_timecode_fraction_is_of_a_frame_not_milliseconds():
    assert parse_timecode("10:13:39:01.936") == (10 * 3600 + 13 * 60 + 39, 1.936)
    assert parse_timecode("00:00:01:30") == (1, 30.0)
    assert parse_timecode("00:61:00:00.000") is None
    assert parse_timecode("garbage") is None


def test_reads_known_values_by_name_in_any_column_order(tmp_path):
    values, a, b = ramp_values(120)
    perm = list(np.random.default_rng(0).permutation(63))
    path = write_take(tmp_path / "take.csv", values, timecodes(120), permute=perm)
    take = read_livelinkface_csv(path)
    assert take.fps == 60 and take.fps_detected
    assert take.names == APPLE_52
    np.testing.assert_allclose(take.values, values, atol=1e-6)
    # times from the timecodes: frame k of a 60 fps take, fraction .25 of a frame on each
    np.testing.assert_allclose(take.times, np.arange(120) / 60, atol=1e-9)
    assert take.rotations.shape == (120, 9)
    np.testing.assert_allclose(take.rotations[5], 0.01 * np.arange(9) + 0.005, atol=1e-6)


def test_to_grid_resamples_onto_25fps_in_model51_order(tmp_path):
    values, a, b = ramp_values(121)  # 0 .. 2.0 s at 60 fps
    take = read_livelinkface_csv(write_take(tmp_path / "take.csv", values, timecodes(121)))
    grid, rotations = take.to_grid()
    assert grid.shape == (51, 51) and rotations.shape == (51, 9)  # 2.0 s -> frames 0..50
    t = np.arange(51) / 25
    for i, name in enumerate(MODEL_51):
        j = APPLE_52.index(name)
        np.testing.assert_allclose(grid[:, i], a[j] + b[j] * t, atol=1e-5, err_msg=name)
    assert "tongueOut" not in MODEL_51


@pytest.mark.parametrize("count_name", ["BlendshapeCount", "BlendShapeCount"])
def test_both_spellings_of_the_count_column(tmp_path, count_name):
    values, _, _ = ramp_values(10)
    take = read_livelinkface_csv(write_take(tmp_path / "t.csv", values, timecodes(10), count_name=count_name))
    assert take.values.shape == (10, 52)


def test_fps_detection_30_and_60_and_override(tmp_path):
    values, _, _ = ramp_values(40)
    t30 = read_livelinkface_csv(write_take(tmp_path / "a.csv", values, timecodes(25, fps=30)))
    assert t30.fps == 30  # frame numbers 0..24 < 30
    np.testing.assert_allclose(t30.times, np.arange(25) / 30, atol=1e-9)
    t60 = read_livelinkface_csv(write_take(tmp_path / "b.csv", values, timecodes(40, step=2)))
    assert t60.fps == 60  # a 60 fps timecode stepping by 2 (30 samples a second)
    np.testing.assert_allclose(t60.times, np.arange(40) * 2 / 60, atol=1e-9)
    given = read_livelinkface_csv(tmp_path / "a.csv", fps=50)
    assert given.fps == 50 and not given.fps_detected
    np.testing.assert_allclose(given.times, np.arange(25) / 50, atol=1e-9)
    with pytest.raises(CaptureImportError, match=r"b\.csv: line \d+: frame number \d+ is not below the given frame rate 30"):
        read_livelinkface_csv(tmp_path / "b.csv", fps=30)


def test_frame_numbers_of_60_or_more_need_fps(tmp_path):
    values, _, _ = ramp_values(3)
    tcs = ["00:00:00:10.000", "00:00:00:40.000", "00:00:00:70.000"]
    path = write_take(tmp_path / "t.csv", values, tcs)
    with pytest.raises(CaptureImportError, match=r"line 4: frame number 70 is 60 or more.*--in-fps"):
        read_livelinkface_csv(path)
    assert read_livelinkface_csv(path, fps=100).times[-1] == pytest.approx(0.6)


def test_broken_rows_fail_by_default_and_are_skipped_on_request(tmp_path):
    values, _, _ = ramp_values(30)
    tcs = timecodes(30)
    broken = [(5, f"{tcs[3]},0"), (6, f"{tcs[3]},0"), (7, "00:00:00:00.000,0")]
    path = write_take(tmp_path / "broken.csv", values, tcs, extra_lines=broken)
    with pytest.raises(CaptureImportError) as err:
        read_livelinkface_csv(path)
    msg = str(err.value)
    assert "broken.csv" in msg and "3 bad rows" in msg and "lines 5, 6, 7" in msg
    assert "2 fields, expected 63" in msg and "--skip-bad-rows" in msg
    take = read_livelinkface_csv(path, skip_bad_rows=True)
    assert take.bad_rows == [5, 6, 7]
    np.testing.assert_allclose(take.values, values, atol=1e-6)  # nothing else lost


@pytest.mark.parametrize("field, text, reason", [
    ("JawOpen", "nan", "JawOpen is nan, expected a finite number"),
    ("EyeBlinkLeft", "inf", "EyeBlinkLeft is inf, expected a finite number"),
    ("MouthClose", "abc", "MouthClose is 'abc', not a number"),
    ("BlendshapeCount", "60", "BlendshapeCount is '60', expected 61"),
    ("Timecode", "1:2", "timecode '1:2' is not hh:mm:ss:ff.fff"),
])
def test_bad_fields_name_line_and_column(tmp_path, field, text, reason):
    values, _, _ = ramp_values(6)
    path = write_take(tmp_path / "t.csv", values, timecodes(6))
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    row = lines[3].split(",")
    row[header.index(field)] = text
    lines[3] = ",".join(row)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(CaptureImportError, match="1 bad row ") as err:
        read_livelinkface_csv(path)
    assert f"line 4: {reason}" in str(err.value)
    assert read_livelinkface_csv(path, skip_bad_rows=True).bad_rows == [4]


def test_values_in_tolerance_kept_unchanged_beyond_it_an_error(tmp_path):
    values, _, _ = ramp_values(6)
    values[2, APPLE_52.index("jawOpen")] = 1.08
    values[3, APPLE_52.index("browInnerUp")] = -0.05
    take = read_livelinkface_csv(write_take(tmp_path / "ok.csv", values, timecodes(6)))
    assert take.values[2, APPLE_52.index("jawOpen")] == pytest.approx(1.08)  # not clipped
    assert take.values[3, APPLE_52.index("browInnerUp")] == pytest.approx(-0.05)
    values[4, APPLE_52.index("mouthSmileLeft")] = 1.5
    path = write_take(tmp_path / "bad.csv", values, timecodes(6))
    with pytest.raises(CaptureImportError, match=r"bad\.csv: line 6: mouthSmileLeft is 1\.5, outside the accepted range \[-0\.1, 1\.1\]"):
        read_livelinkface_csv(path, skip_bad_rows=True)  # a range error is not a skippable row


def test_duplicated_and_backwards_timecodes(tmp_path):
    values, _, _ = ramp_values(6)
    tcs = timecodes(6)
    tcs[3] = tcs[2]
    with pytest.raises(CaptureImportError, match=r"dup\.csv: line 5: time .* repeats that of line 4; expected strictly increasing"):
        read_livelinkface_csv(write_take(tmp_path / "dup.csv", values, tcs))
    tcs = timecodes(6)
    tcs[3], tcs[4] = tcs[4], tcs[3]
    with pytest.raises(CaptureImportError, match=r"back\.csv: line 6: time goes back from .* \(line 5\)"):
        read_livelinkface_csv(write_take(tmp_path / "back.csv", values, tcs))


def test_exact_duplicate_row_is_dropped_and_reported(tmp_path):
    values, _, _ = ramp_values(6)
    path = write_take(tmp_path / "t.csv", values, timecodes(6))
    lines = path.read_text().splitlines()
    lines.insert(3, lines[2])  # line 3 written twice
    path.write_text("\n".join(lines) + "\n")
    take = read_livelinkface_csv(path)
    assert take.values.shape == (6, 52)
    assert take.repairs == ["1 exact duplicate row(s) dropped (first at line 4)"]


def test_midnight_wrap_is_repaired(tmp_path):
    values, _, _ = ramp_values(4)
    tcs = ["23:59:59:58.000", "23:59:59:59.000", "00:00:00:00.000", "00:00:00:01.000"]
    take = read_livelinkface_csv(write_take(tmp_path / "t.csv", values, tcs))
    np.testing.assert_allclose(take.times, np.arange(4) / 60, atol=1e-9)
    assert "midnight" in take.repairs[0]


def test_header_problems(tmp_path):
    values, _, _ = ramp_values(3)
    path = write_take(tmp_path / "t.csv", values, timecodes(3))
    text = path.read_text()
    (tmp_path / "unknown.csv").write_text(text.replace("JawOpen", "JawOpn", 1))
    with pytest.raises(CaptureImportError, match=r"unknown\.csv:1: unknown column 'JawOpn' \(column \d+\).*did you mean jawopen"):
        read_livelinkface_csv(tmp_path / "unknown.csv")
    (tmp_path / "twice.csv").write_text(text.replace("JawLeft", "JawOpen", 1))
    with pytest.raises(CaptureImportError, match=r"twice\.csv:1: column 'JawOpen' appears twice"):
        read_livelinkface_csv(tmp_path / "twice.csv")
    header, *rest = text.splitlines()
    cols = header.split(",")
    drop = cols.index("CheekPuff")
    cut = lambda line: ",".join(f for i, f in enumerate(line.split(",")) if i != drop)  # noqa: E731
    (tmp_path / "missing.csv").write_text("\n".join(cut(x) for x in [header, *rest]) + "\n")
    with pytest.raises(CaptureImportError, match=r"missing\.csv:1: missing blendshape column\(s\): cheekPuff"):
        read_livelinkface_csv(tmp_path / "missing.csv")
    drop = cols.index("HeadRoll")
    (tmp_path / "rot.csv").write_text("\n".join(cut(x) for x in [header, *rest]) + "\n")
    with pytest.raises(CaptureImportError, match=r"rot\.csv:1: missing rotation column\(s\): HeadRoll"):
        read_livelinkface_csv(tmp_path / "rot.csv")
    (tmp_path / "notime.csv").write_text(text.replace("Timecode", "Time", 1))
    with pytest.raises(CaptureImportError, match=r"notime\.csv:1: unknown column 'Time'"):
        read_livelinkface_csv(tmp_path / "notime.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(CaptureImportError, match=r"empty\.csv:1: empty file"):
        read_livelinkface_csv(tmp_path / "empty.csv")
    with pytest.raises(CaptureImportError, match=r"absent\.csv: cannot read"):
        read_livelinkface_csv(tmp_path / "absent.csv")


def test_take_without_rotations_and_with_trailing_commas(tmp_path):
    values, _, _ = ramp_values(5)
    path = write_take(tmp_path / "t.csv", values, timecodes(5), rotations=False)
    take = read_livelinkface_csv(path)
    assert take.rotations is None and take.to_grid()[1] is None
    (tmp_path / "comma.csv").write_text("".join(line + ",\n" for line in path.read_text().splitlines()))
    np.testing.assert_allclose(read_livelinkface_csv(tmp_path / "comma.csv").values, take.values)


def test_select_takes_leaves_out_neutral_and_duplicate_raw(tmp_path):
    files = [tmp_path / n for n in ("A_1_iPhone_cal.csv", "A_1_iPhone_raw.csv", "A_1_iPhone_neutral.csv",
                                    "B_2_iPhone_raw.csv")]
    kept, left_out = select_takes(files)
    assert [f.name for f in kept] == ["A_1_iPhone_cal.csv", "B_2_iPhone_raw.csv"]
    assert {f.name for f, _ in left_out} == {"A_1_iPhone_raw.csv", "A_1_iPhone_neutral.csv"}
