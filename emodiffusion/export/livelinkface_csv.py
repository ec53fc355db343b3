"""Live Link Face CSV, written the way Epic's iPhone app writes it.

    Timecode,BlendshapeCount,EyeBlinkLeft,...,TongueOut,HeadYaw,...,RightEyeRoll
    00:00:00:00.000,61,0.0000645827,...

- the 52 blendshapes in the app's column order (``blendshapes.ORDERS["livelinkface"]``: Apple's
  with JawRight before JawLeft and MouthRight before MouthLeft), PascalCase;
- then the nine head and eye rotations (``blendshapes.LIVE_LINK_ROTATIONS``), zeros if not given;
- ``BlendshapeCount`` is 61 on every row; values with 10 decimals; TongueOut is 0;
- the timecode is ``hh:mm:ss:ff.fff`` where the fraction after the dot is of a FRAME.

The caller (``files.export_animation``) resamples the curves onto the output grid first. The
app records at 60 (or 30) fps; other whole rates are written on request (timecodes at that
rate), with a note, since Unreal's importer assumes 30 or 60. A take's own timecodes, when the
animation carries them (read from a CSV), are written back unchanged.

The header is the newer app's (``BlendshapeCount``; takes from older versions say
``BlendShapeCount``, and the reader takes both).
"""

from __future__ import annotations

import math
import re

import numpy as np

from emodiffusion import fileio
from emodiffusion.blendshapes import LIVE_LINK_ROTATIONS, MODEL_51, ORDERS, reorder

LLF_ORDER = ORDERS["livelinkface"]
VALUE_COUNT = len(LLF_ORDER) + len(LIVE_LINK_ROTATIONS)     # 61
HEADER = ",".join(["Timecode", "BlendshapeCount", *LLF_ORDER, *LIVE_LINK_ROTATIONS])
_TIMECODE = re.compile(r"^(\d{2}):(\d{2}):(\d{2}):(\d{2})$")


def parse_timecode_start(text: str, fps: int) -> int:
    """``hh:mm:ss:ff`` -> a frame count at ``fps``."""
    m = _TIMECODE.match(text.strip())
    if not m:
        raise ValueError(f"timecode_start {text!r}: expected hh:mm:ss:ff")
    h, mi, s, f = (int(g) for g in m.groups())
    if mi >= 60 or s >= 60 or f >= fps:
        raise ValueError(f"timecode_start {text!r}: minutes/seconds must be < 60 and frames < {fps}")
    return ((h * 60 + mi) * 60 + s) * fps + f


def split_timecode(text: str) -> tuple[int, float]:
    """``hh:mm:ss:ff[.fff]`` -> (whole seconds, frames as ff.fff), as the importer reads it."""
    from emodiffusion.data.importers.livelinkface import parse_timecode

    parsed = parse_timecode(text)
    if parsed is None:
        raise ValueError(f"timecode {text!r}: expected hh:mm:ss:ff.fff")
    return parsed


def grid_timecodes(start: str, start_fps: float, step: int, frames: int) -> tuple[str, ...]:
    """``frames`` timecodes at ``start_fps``, ``step`` timecode frames apart from ``start``."""
    whole, ff = split_timecode(start)
    rate = int(round(start_fps))
    first = whole * rate + int(ff)
    return tuple(format_timecode(first + k * step, rate, ff - int(ff)) for k in range(frames))


def retime(timecodes, timecode_fps: float, fps: float, frames: int) -> tuple[str, ...]:
    """New timecodes on the ``fps`` grid (timecode rate ``fps``) from the first of ``timecodes``."""
    whole, ff = split_timecode(timecodes[0])
    seconds = whole + ff / timecode_fps
    rate = int(round(fps))
    start = int(math.floor(seconds * rate + 1e-6))
    return tuple(format_timecode(start + k, rate) for k in range(frames))


def format_timecode(frame: int, fps: int, fraction: float = 0.0) -> str:
    """Frame number -> ``hh:mm:ss:ff.fff`` (``fraction`` of a frame after the dot)."""
    seconds, ff = divmod(int(frame), fps)
    minutes, ss = divmod(seconds, 60)
    hh, mm = divmod(minutes, 60)
    return f"{hh % 24:02d}:{mm:02d}:{ss:02d}:{ff:02d}.{int(round(fraction * 1000)):03d}"


def _fmt(row: np.ndarray) -> str:
    return ",".join(f"{v:.10f}" for v in np.round(row.astype(np.float64), 10) + 0.0)  # + 0.0: no "-0.0"


def write_livelinkface_csv(path, values, fps, *, rotations=None, overwrite=False,
                           timecode_start: str | None = None, timecodes=None) -> list[str]:
    """Write [T, 51] curves that are already on the ``fps`` grid (a whole number of frames a
    second); ``timecodes`` (one per frame, as read from a take) are written as given."""
    rate = int(round(fps))
    if rate != fps or not 1 <= rate <= 120:
        raise ValueError(f"Live Link Face CSV: frame rate must be a whole number of frames a second "
                         f"(the app records 60 or 30), got {fps:g}")
    if timecodes is not None and len(timecodes) != len(values):
        raise ValueError(f"Live Link Face CSV: {len(timecodes)} timecodes for {len(values)} frames")
    if timecodes is not None and timecode_start is not None:
        raise ValueError("Live Link Face CSV: give timecodes or timecode_start, not both")
    first = parse_timecode_start(timecode_start or "00:00:00:00", rate)
    values52 = reorder(np.asarray(values, dtype=np.float64), MODEL_51, LLF_ORDER, fill_missing=0.0)
    rot = np.zeros((len(values52), len(LIVE_LINK_ROTATIONS))) if rotations is None else np.asarray(rotations)
    lines = [HEADER]
    for k in range(len(values52)):
        tc = timecodes[k] if timecodes is not None else format_timecode(first + k, rate)
        lines.append(f"{tc},{VALUE_COUNT},{_fmt(values52[k])},{_fmt(rot[k])}")
    fileio.write_text(path, "\n".join(lines) + "\n", overwrite=overwrite)
    notes = ["TongueOut is written as 0 (the model has no tongue channel)"]
    if rate not in (30, 60):
        notes.append(f"{rate} fps: the app records 60 or 30 and Unreal's importer assumes one of those; "
                     f"read it back with --in-fps {rate} if a take is shorter than two seconds")
    if rotations is None:
        notes.append("head and eye rotation columns are 0 (none given)")
    if rate == 60 and len(values52) <= 30 and timecodes is None:
        notes.append("a take this short never shows a frame number above 30: importers that guess the rate "
                     "(Unreal's) will read it as 30 fps")
    return notes
