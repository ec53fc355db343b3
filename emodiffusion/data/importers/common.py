"""What every importer shares: the error type, a read capture, value checks, bad-row handling,
emotion mapping and the import options.

A format module turns one file into a ``Capture`` (curves at their own times, names as found);
``write_corpus.py`` resamples it onto the 25 fps grid, pairs and aligns its audio and writes the
corpus.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from emodiffusion.blendshapes import VALUE_RANGE, VALUE_TOLERANCE
from emodiffusion.data.corpus import SPLITS
from emodiffusion.emotions import normalize_emotion

#: Accepted blendshape values. ARKit weights run 0..1, real captures overshoot a little (seen up
#: to 1.08), so values within the tolerance are kept unchanged; anything beyond is an error,
#: never clipped.
ACCEPTED_RANGE = (VALUE_RANGE[0] - VALUE_TOLERANCE, VALUE_RANGE[1] + VALUE_TOLERANCE)

#: How many bad-row locations an error message lists before "...".
_SHOWN = 5


class CaptureImportError(ValueError):
    """A capture that cannot be imported; the message names the file, the place and the fix."""


@dataclass
class Capture:
    """One animation file read into memory, before resampling."""

    path: Path
    format: str                     # "livelinkface", "beat", "emotalk", "audio2face"
    fps: float                      # the source's nominal frame rate (detected, stated or given)
    times: np.ndarray               # float64 [N], seconds from the first kept frame (0 first)
    names: tuple[str, ...]          # canonical names of the value columns
    values: np.ndarray              # float32 [N, C], columns in ``names`` order
    rotations: np.ndarray | None = None  # float32 [N, 9] head and eye rotations, if the file has them
    start: float = 0.0              # time of the first kept frame on the audio's clock, seconds
    bad_rows: list[str] = field(default_factory=list)   # locations of the rows dropped
    repairs: list[str] = field(default_factory=list)    # documented repairs applied, for the summary
    audio_names: tuple[str, ...] = ()                   # audio file names the capture itself points to

    @property
    def duration(self) -> float:
        return float(self.times[-1]) if self.times.size else 0.0


@dataclass
class ImportOptions:
    """What the user chose on the command line (the same for every file of one import)."""

    split: str = "train"
    speaker: str | None = None
    language: str | None = None
    emotion: str | None = None                          # for every clip (or files the map misses)
    emotion_map: dict[str, str] = field(default_factory=dict)  # slate / folder / stem -> emotion
    skip_bad_rows: bool = False
    no_audio: bool = False                              # write silence, mark extra["audio"] = "none"
    audio: Path | None = None                           # explicit audio file (one input only)
    audio_offset: float = 0.0                           # extra seconds of audio before the first frame
    fps: float | None = None                            # override the source frame rate
    order: str | None = None                            # column order of a headerless format (EmoTalk)

    def __post_init__(self):
        if self.split not in SPLITS:
            raise CaptureImportError(f"--split is {self.split!r}; expected one of {', '.join(SPLITS)}")
        self.emotion = normalize_emotion(self.emotion, where="--emotion")
        self.emotion_map = {k.strip().lower(): normalize_emotion(v, where=f"--emotion-map {k}")
                            for k, v in self.emotion_map.items()}
        if self.fps is not None and not (np.isfinite(self.fps) and self.fps > 0):
            raise CaptureImportError(f"--in-fps is {self.fps}; expected a positive frame rate")
        if not np.isfinite(self.audio_offset):
            raise CaptureImportError(f"--audio-offset is {self.audio_offset}; expected a number of seconds")
        if self.no_audio and self.audio is not None:
            raise CaptureImportError("--audio and --no-audio exclude each other")


def parse_emotion_map(text: str | None) -> dict[str, str]:
    """``Angry=angry,Fearful=scared`` or the path of a JSON object {"Angry": "angry", ...}."""
    if not text:
        return {}
    path = Path(text)
    if path.suffix.lower() == ".json" or path.is_file():
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise CaptureImportError(f"--emotion-map {path}: cannot read ({exc})") from None
        except json.JSONDecodeError as exc:
            raise CaptureImportError(f"--emotion-map {path}: not valid JSON ({exc})") from None
        if not isinstance(data, dict) or not all(isinstance(v, str) for v in data.values()):
            raise CaptureImportError(f"--emotion-map {path}: expected a JSON object of name -> emotion strings")
        return {str(k): v for k, v in data.items()}
    out: dict[str, str] = {}
    for item in text.split(","):
        if not item.strip():
            continue
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise CaptureImportError(f"--emotion-map: {item!r} is not NAME=EMOTION (e.g. Angry=angry,Fearful=scared)")
        out[key.strip()] = value.strip()
    return out


def emotion_keys(path: Path) -> list[str]:
    """Names a mapping may use for a file: its stem, its slate (stem before the first '_', as in
    Live Link Face's <Slate>_<Take>_<Subject>.csv) and its folder's name; lower case."""
    stem = path.stem
    keys = [stem, stem.split("_")[0], path.parent.name]
    return [k.lower() for k in dict.fromkeys(keys) if k]


def resolve_emotion(path: Path, opts: ImportOptions) -> str | None:
    if not opts.emotion_map:
        return opts.emotion
    found = {k: opts.emotion_map[k] for k in emotion_keys(path) if k in opts.emotion_map}
    if len(set(found.values())) > 1:
        raise CaptureImportError(f"{path}: --emotion-map gives it different emotions ({found})")
    if found:
        return next(iter(found.values()))
    if opts.emotion is not None:
        return opts.emotion
    raise CaptureImportError(
        f"{path}: --emotion-map has none of its names ({', '.join(emotion_keys(path))}); "
        f"map keys: {', '.join(opts.emotion_map)}. Add one, or give --emotion as the default")


def raise_or_skip_bad_rows(path: Path, bad: Sequence[tuple[str, str]], skip: bool, unit: str = "rows") -> list[str]:
    """``bad`` is [(location, reason), ...]. Without ``skip`` raise naming the first ones and the
    count; with it return the locations (dropped by the caller, reported in the summary)."""
    if not bad or skip:
        return [loc for loc, _ in bad]
    locations = [loc for loc, _ in bad[:_SHOWN]]
    if len(locations) > 1 and all(loc.startswith("line ") for loc in locations):  # "lines 384, 385, ..." reads better
        locations = ["lines " + ", ".join(loc[5:] for loc in locations)]
    shown = ", ".join(locations) + (", ..." if len(bad) > _SHOWN else "")
    first_loc, first_reason = bad[0]
    raise CaptureImportError(
        f"{path}: {len(bad)} bad {unit if len(bad) > 1 else unit.rstrip('s')} ({shown}); first, {first_loc}: {first_reason}. "
        "Fix the file, or pass --skip-bad-rows to drop them (the gap is interpolated and reported)")


def check_value_range(path: Path, values: np.ndarray, names: Sequence[str], locate: Callable[[int], str]) -> None:
    """Error at the first value outside ``ACCEPTED_RANGE``; ``locate(row)`` names the row."""
    low, high = ACCEPTED_RANGE
    outside = (values < low) | (values > high)
    if not outside.any():
        return
    rows, cols = np.nonzero(outside)
    r, c = int(rows[0]), int(cols[0])
    raise CaptureImportError(
        f"{path}: {locate(r)}: {names[c]} is {float(values[r, c]):.6g}, outside the accepted range "
        f"[{low:g}, {high:g}] (ARKit weights run 0..1 with a small tolerance for real captures); "
        f"{int(outside.sum())} value(s) out of range in all. The file may use another scale (0..100?)")


def check_increasing(path: Path, times: np.ndarray, locate: Callable[[int], str]) -> None:
    """Error at the first sample whose time does not come after the previous one."""
    if times.size < 2:
        return
    steps = np.diff(times)
    bad = np.flatnonzero(steps <= 0)
    if bad.size == 0:
        return
    i = int(bad[0]) + 1
    if steps[i - 1] == 0:
        what = f"time {times[i]:.6f} s repeats that of {locate(i - 1)}"
    else:
        what = f"time goes back from {times[i - 1]:.6f} s ({locate(i - 1)}) to {times[i]:.6f} s"
    raise CaptureImportError(
        f"{path}: {locate(i)}: {what}; expected strictly increasing times ({bad.size} such step(s) in all)")


def read_text(path: Path, what: str) -> str:
    """A capture file's text (UTF-8, a BOM allowed); errors name the file and what was expected."""
    try:
        return path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise CaptureImportError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise CaptureImportError(f"{path}: not UTF-8 text (byte {exc.start}); expected {what}") from None


def load_json(path: Path, what: str):
    """Parse a JSON file; errors name the file, line and column."""
    text = read_text(path, what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CaptureImportError(f"{path}:{exc.lineno}:{exc.colno}: not valid JSON ({exc.msg}); expected {what}") from None


def is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def numeric_row(row, width: int) -> str | None:
    """Why ``row`` is not a list of ``width`` finite numbers, or None if it is."""
    if not isinstance(row, list):
        return f"expected a list of {width} numbers, got {type(row).__name__}"
    if len(row) != width:
        return f"{len(row)} values, expected {width}"
    for j, x in enumerate(row):
        if not is_number(x):
            return f"value {j} is {x!r}, not a number"
        if not np.isfinite(x):
            return f"value {j} is {x}, expected a finite number"
    return None


def safe_clip_id(stem: str) -> str:
    """A clip id usable as a file name: letters, digits, '_', '-', '.'."""
    clip = re.sub(r"[^A-Za-z0-9_.-]+", "-", stem).strip("-.")
    return clip or "clip"

