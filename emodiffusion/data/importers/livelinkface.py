"""Live Link Face takes (Epic's iPhone app): the CSV of blendshape curves plus the take's audio.

The CSV header is ``Timecode,BlendshapeCount,`` (``BlendShapeCount`` in some exports), the 52
blendshapes in PascalCase, then 9 head/eye rotations; columns are found by name, in any order.
The timecode ``hh:mm:ss:ff.fff`` counts frames, and the part after the dot is a FRACTION OF A
FRAME: seconds = h*3600 + m*60 + s + ff.fff / fps. The file does not state its rate: as in
Unreal's importer, any frame number of 30 or more means 60 fps, otherwise 30 (``fps`` overrides).
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from emodiffusion.blendshapes import APPLE_52, LIVE_LINK_ROTATIONS, MODEL_51, canonical, is_blendshape, reorder
from emodiffusion.data.importers.common import (
    Capture, CaptureImportError, ImportOptions, check_increasing, check_value_range, raise_or_skip_bad_rows, read_text,
)
from emodiffusion.data.importers.resampling import resample_to_grid

SUFFIX = ".csv"
_TIMECODE = re.compile(r"^(\d{1,2}):(\d{2}):(\d{2}):(\d{1,3})(?:\.(\d+))?$")
_ROTATIONS_BY_LOWER = {n.lower(): n for n in LIVE_LINK_ROTATIONS}
_TIME_COLUMN = "timecode"
_COUNT_COLUMN = "blendshapecount"  # BlendshapeCount or BlendShapeCount: compared in lower case
_DAY = 86400.0


@dataclass
class LiveLinkTake:
    """A Live Link Face CSV as read: Apple-order values at the take's own times."""

    path: Path
    fps: float                       # detected from the timecodes, or given
    times: np.ndarray                # float64 [N], seconds from the first kept frame
    names: tuple[str, ...]           # the 52 canonical camelCase names, Apple order
    values: np.ndarray               # float32 [N, 52], Apple order
    rotations: np.ndarray | None     # float32 [N, 9] (HeadYaw ... RightEyeRoll) or None
    bad_rows: list[int] = field(default_factory=list)      # 1-based line numbers dropped
    lines: np.ndarray | None = None  # 1-based line number of each kept row
    start_timecode: str = ""
    fps_detected: bool = True
    repairs: list[str] = field(default_factory=list)

    def to_grid(self, fps: float = 25.0) -> tuple[np.ndarray, np.ndarray | None]:
        """(values51 [T, 51] model51 order, rotations [T, 9] or None) on the grid t = k / fps."""
        values51 = reorder(self.values, self.names, MODEL_51, where=str(self.path))
        rotations = None if self.rotations is None else resample_to_grid(self.times, self.rotations, fps)
        return resample_to_grid(self.times, values51, fps), rotations

    def to_capture(self) -> Capture:
        return Capture(
            path=self.path, format="livelinkface", fps=self.fps, times=self.times, names=self.names,
            values=self.values, rotations=self.rotations, start=0.0,  # the take's audio starts at its first frame
            bad_rows=[f"line {n}" for n in self.bad_rows], repairs=list(self.repairs))


@dataclass
class _Columns:
    count: int                       # fields per row
    time: int
    blendshape_count: int | None
    blendshapes: list[tuple[int, str]]   # (column, canonical name)
    rotations: list[int]             # columns in LIVE_LINK_ROTATIONS order, or []
    trailing_comma: bool
    header: list[str]                # the names as written, for messages


def _unknown_column(path: Path, raw: str, col: int) -> CaptureImportError:
    known = [_TIME_COLUMN, _COUNT_COLUMN, *(n.lower() for n in APPLE_52), *_ROTATIONS_BY_LOWER]
    close = difflib.get_close_matches(raw.strip().lower(), known, n=2)
    hint = f"; did you mean {' or '.join(close)}?" if close else ""
    return CaptureImportError(
        f"{path}:1: unknown column {raw!r} (column {col + 1}); expected Timecode, BlendshapeCount, the 52 ARKit "
        f"blendshapes and the 9 head/eye rotations{hint}")


def _read_header(path: Path, line: str) -> _Columns:
    names = [c.strip() for c in line.split(",")]
    trailing = len(names) > 1 and names[-1] == ""
    if trailing:
        names = names[:-1]
    time_col = count_col = None
    blendshapes: dict[str, int] = {}
    rotations: dict[str, int] = {}
    for col, raw in enumerate(names):
        key = raw.lower()
        if key in (_TIME_COLUMN, _COUNT_COLUMN):
            if (time_col if key == _TIME_COLUMN else count_col) is not None:
                raise CaptureImportError(f"{path}:1: column {raw!r} appears twice")
            if key == _TIME_COLUMN:
                time_col = col
            else:
                count_col = col
        elif key in _ROTATIONS_BY_LOWER or is_blendshape(raw):
            table, name = ((rotations, _ROTATIONS_BY_LOWER[key]) if key in _ROTATIONS_BY_LOWER
                           else (blendshapes, canonical(raw)))
            if name in table:
                raise CaptureImportError(f"{path}:1: column {raw!r} appears twice (columns {table[name] + 1} and {col + 1})")
            table[name] = col
        else:
            raise _unknown_column(path, raw, col)
    if time_col is None:
        raise CaptureImportError(f"{path}:1: no Timecode column; expected a Live Link Face CSV header "
                                 "(Timecode,BlendshapeCount,EyeBlinkLeft,...)")
    missing = [n for n in APPLE_52 if n not in blendshapes]
    if missing:
        raise CaptureImportError(f"{path}:1: missing blendshape column(s): {', '.join(missing)}; expected all 52")
    if rotations and len(rotations) != len(LIVE_LINK_ROTATIONS):
        absent = [n for n in LIVE_LINK_ROTATIONS if n not in rotations]
        raise CaptureImportError(f"{path}:1: missing rotation column(s): {', '.join(absent)}; expected all 9 or none")
    return _Columns(
        count=len(names), time=time_col, blendshape_count=count_col,
        blendshapes=[(c, n) for n, c in blendshapes.items()],
        rotations=[rotations[n] for n in LIVE_LINK_ROTATIONS] if rotations else [],
        trailing_comma=trailing, header=names)


def parse_timecode(text: str) -> tuple[int, float] | None:
    """``hh:mm:ss:ff.fff`` -> (whole seconds, frames as ff.fff), or None if malformed."""
    m = _TIMECODE.match(text.strip())
    if not m:
        return None
    h, mi, s, ff, frac = m.groups()
    if int(mi) >= 60 or int(s) >= 60:
        return None
    return int(h) * 3600 + int(mi) * 60 + int(s), float(f"{ff}.{frac or '0'}")


def _parse_rows(path: Path, lines: list[str], cols: _Columns):
    """Good rows as arrays, and the bad ones as [(line number, reason)]."""
    value_cols = [c for c, _ in cols.blendshapes] + cols.rotations
    value_names = [n for _, n in cols.blendshapes] + list(LIVE_LINK_ROTATIONS[: len(cols.rotations)])
    expected_count = len(value_cols)
    kept_lines, seconds, frames, rows, bad = [], [], [], [], []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue  # blank lines (a trailing newline, an editor's empty line) carry nothing
        fields = line.split(",")
        if cols.trailing_comma and len(fields) == cols.count + 1 and not fields[-1].strip():
            fields = fields[:-1]
        if len(fields) != cols.count:
            lost = (cols.blendshape_count is not None and len(fields) > cols.blendshape_count
                    and fields[cols.blendshape_count].strip() == "0")
            hint = " (BlendshapeCount 0: the app tracked no face)" if lost else ""
            bad.append((lineno, f"{len(fields)} fields, expected {cols.count} as in the header{hint}"))
            continue
        tc = parse_timecode(fields[cols.time])
        if tc is None:
            bad.append((lineno, f"timecode {fields[cols.time]!r} is not hh:mm:ss:ff.fff"))
            continue
        if cols.blendshape_count is not None:
            count = fields[cols.blendshape_count].strip()
            if count != str(expected_count):
                bad.append((lineno, f"BlendshapeCount is {count!r}, expected {expected_count} (tracking lost?)"))
                continue
        try:
            row = [float(fields[c]) for c in value_cols]
        except ValueError:
            j = next(j for j, c in enumerate(value_cols) if not _is_float(fields[c]))
            bad.append((lineno, f"{cols.header[value_cols[j]]} is {fields[value_cols[j]].strip()!r}, not a number"))
            continue
        if not all(np.isfinite(row)):
            j = next(j for j, v in enumerate(row) if not np.isfinite(v))
            bad.append((lineno, f"{cols.header[value_cols[j]]} is {row[j]}, expected a finite number"))
            continue
        kept_lines.append(lineno)
        seconds.append(tc[0])
        frames.append(tc[1])
        rows.append(row)
    return kept_lines, seconds, frames, rows, bad, value_names


def _is_float(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def _choose_fps(path: Path, lines: np.ndarray, frames: np.ndarray, fps: float | None) -> tuple[float, bool]:
    whole = np.floor(frames)
    top = int(np.argmax(whole))
    if fps is not None:
        if whole[top] >= fps:
            raise CaptureImportError(f"{path}: line {lines[top]}: frame number {int(whole[top])} is not below "
                                     f"the given frame rate {fps:g}; expected frames 0..{int(np.ceil(fps)) - 1}")
        return float(fps), False
    if whole[top] >= 60:
        raise CaptureImportError(f"{path}: line {lines[top]}: frame number {int(whole[top])} is 60 or more, so this "
                                 "is not a 30 or 60 fps take; pass --in-fps with its frame rate")
    return (60.0 if whole[top] >= 30 else 30.0), True


def read_livelinkface_csv(path: str | Path, fps: float | None = None, skip_bad_rows: bool = False) -> LiveLinkTake:
    """Read a Live Link Face CSV. Bad rows (wrong field count, BlendshapeCount not matching,
    malformed timecode or number, NaN/inf) raise unless ``skip_bad_rows``; see docs/importers.md."""
    path = Path(path)
    text = read_text(path, "a Live Link Face CSV")
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise CaptureImportError(f"{path}:1: empty file or empty header line; expected a Live Link Face CSV header")
    cols = _read_header(path, lines[0])
    kept_lines, seconds, frames, rows, bad, value_names = _parse_rows(path, lines, cols)
    raise_or_skip_bad_rows(path, [(f"line {n}", why) for n, why in bad], skip_bad_rows)
    if not rows:
        raise CaptureImportError(f"{path}: no usable data rows ({len(bad)} bad)")
    line_no = np.asarray(kept_lines)
    frames_arr = np.asarray(frames, dtype=np.float64)
    rate, detected = _choose_fps(path, line_no, frames_arr, fps)
    secs = np.asarray(seconds, dtype=np.float64) + frames_arr / rate
    values = np.asarray(rows, dtype=np.float64)
    repairs: list[str] = []

    wraps = np.flatnonzero(np.diff(secs) < -_DAY / 2)  # 23:59:59 -> 00:00:00
    if wraps.size:
        for i in wraps:
            secs[i + 1:] += _DAY
        repairs.append(f"timecode passes midnight at line {line_no[wraps[0] + 1]} (24 h added)")
    same = np.flatnonzero((np.diff(secs) == 0) & np.all(values[1:] == values[:-1], axis=1)) + 1
    if same.size:  # a row written twice: identical timecode and values carry nothing new
        keep = np.ones(secs.size, bool)
        keep[same] = False
        repairs.append(f"{same.size} exact duplicate row(s) dropped (first at line {line_no[same[0]]})")
        secs, values, line_no = secs[keep], values[keep], line_no[keep]
    check_increasing(path, secs, lambda i: f"line {line_no[i]}")
    n_bs = len(cols.blendshapes)
    check_value_range(path, values[:, :n_bs], value_names[:n_bs], lambda i: f"line {line_no[i]}")
    blendshapes = reorder(values[:, :n_bs], value_names[:n_bs], APPLE_52, where=str(path))
    first = lines[kept_lines[0] - 1].split(",")[cols.time].strip()
    return LiveLinkTake(
        path=path, fps=rate, times=secs - secs[0], names=APPLE_52, values=blendshapes.astype(np.float32),
        rotations=values[:, n_bs:].astype(np.float32) if cols.rotations else None,
        bad_rows=[n for n, _ in bad], lines=line_no, start_timecode=first, fps_detected=detected, repairs=repairs)


def read_capture(path: Path, opts: ImportOptions) -> Capture:
    return read_livelinkface_csv(path, opts.fps, opts.skip_bad_rows).to_capture()


def select_takes(files: list[Path]) -> tuple[list[Path], list[tuple[Path, str]]]:
    """When importing a folder: leave out ``*_neutral.csv`` (the calibration pose, not a performance)
    and ``*_raw.csv`` when the same take's calibrated CSV is there too."""
    names = {f.with_suffix("").as_posix().lower() for f in files}
    kept, left_out = [], []
    for f in files:
        stem = f.stem.lower()
        base = f.with_suffix("").as_posix().lower()
        if stem.endswith("_neutral"):
            left_out.append((f, "a neutral calibration pose"))
        elif stem.endswith("_raw") and ({base[:-4] + "_cal", base[:-4]} & names):
            left_out.append((f, "the raw variant of a take whose calibrated CSV is imported"))
        else:
            kept.append(f)
    return kept, left_out
