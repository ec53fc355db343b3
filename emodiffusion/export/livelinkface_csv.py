"""Live Link Face CSV, written the way Epic's iPhone app writes it.

    Timecode,BlendshapeCount,EyeBlinkLeft,...,TongueOut,HeadYaw,...,RightEyeRoll
    00:00:00:00.000,61,0.0000645827,...

- the 52 blendshapes in the app's column order (``blendshapes.ORDERS["livelinkface"]``: Apple's
  with JawRight before JawLeft and MouthRight before MouthLeft), PascalCase;
- then the nine head and eye rotations (``blendshapes.LIVE_LINK_ROTATIONS``), zeros if not given;
- ``BlendshapeCount`` is 61 on every row; values with 10 decimals; TongueOut is 0;
- the timecode is ``hh:mm:ss:ff.fff`` where the fraction after the dot is of a FRAME.

The caller (``files.export_animation``) resamples the curves onto the 30 or 60 fps grid first.
"""

from __future__ import annotations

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


def format_timecode(frame: int, fps: int, fraction: float = 0.0) -> str:
    """Frame number -> ``hh:mm:ss:ff.fff`` (``fraction`` of a frame after the dot)."""
    seconds, ff = divmod(int(frame), fps)
    minutes, ss = divmod(seconds, 60)
    hh, mm = divmod(minutes, 60)
    return f"{hh % 24:02d}:{mm:02d}:{ss:02d}:{ff:02d}.{int(round(fraction * 1000)):03d}"


def _fmt(row: np.ndarray) -> str:
    return ",".join(f"{v:.10f}" for v in np.round(row.astype(np.float64), 10) + 0.0)  # + 0.0: no "-0.0"


def write_livelinkface_csv(path, values, fps, *, rotations=None, overwrite=False,
                           timecode_start: str = "00:00:00:00") -> list[str]:
    """Write [T, 51] curves that are already on the ``fps`` (30 or 60) grid."""
    rate = int(round(fps))
    if rate != fps or rate not in (30, 60):
        raise ValueError(f"Live Link Face CSV: frame rate must be 30 or 60, got {fps:g}")
    first = parse_timecode_start(timecode_start, rate)
    values52 = reorder(np.asarray(values, dtype=np.float64), MODEL_51, LLF_ORDER, fill_missing=0.0)
    rot = np.zeros((len(values52), len(LIVE_LINK_ROTATIONS))) if rotations is None else np.asarray(rotations)
    lines = [HEADER]
    for k in range(len(values52)):
        lines.append(f"{format_timecode(first + k, rate)},{VALUE_COUNT},{_fmt(values52[k])},{_fmt(rot[k])}")
    fileio.write_text(path, "\n".join(lines) + "\n", overwrite=overwrite)
    notes = ["TongueOut is written as 0 (the model has no tongue channel)"]
    if rotations is None:
        notes.append("head and eye rotation columns are 0 (none given)")
    if rate == 60 and len(values52) <= 30:
        notes.append("a take this short never shows a frame number above 30: importers that guess the rate "
                     "(Unreal's) will read it as 30 fps")
    return notes
