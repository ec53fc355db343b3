"""BEAT face data: ``{"names": [...], "frames": [{"time": t, "weights": [...]}, ...]}``.

BEAT was captured with ARKit on an iPhone at 60 fps. The channel names are read from the file
(51 or 52, any order, any case) and mapped by name; ``time`` is taken as seconds on the clip's
audio clock (the clip starts at the first frame, audio before it is cut).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from emodiffusion.blendshapes import MODEL_51, index_map
from emodiffusion.data.importers.common import (
    Capture, CaptureImportError, ImportOptions, check_increasing, check_value_range, is_number, load_json,
    numeric_row, raise_or_skip_bad_rows,
)

NOMINAL_FPS = 60.0
SUFFIX = ".json"
_WHAT = 'a BEAT face JSON ({"names": [...], "frames": [{"time": t, "weights": [...]}, ...]})'


def read_beat_json(path: str | Path, fps: float | None = None, skip_bad_rows: bool = False) -> Capture:
    """Read a BEAT face JSON. With ``fps`` the ``time`` fields are ignored and frame i sits at i / fps."""
    path = Path(path)
    data = load_json(path, _WHAT)
    if not isinstance(data, dict):
        raise CaptureImportError(f"{path}: top level is {type(data).__name__}; expected {_WHAT}")
    missing = [k for k in ("names", "frames") if k not in data]
    if missing:
        raise CaptureImportError(f"{path}: no {' or '.join(repr(k) for k in missing)} field; expected {_WHAT}")
    names = data["names"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise CaptureImportError(f"{path}: field 'names' must be a non-empty list of blendshape names")
    index_map(names, MODEL_51, where=f"{path}: field 'names'")  # unknown, duplicated or missing names raise
    frames = data["frames"]
    if not isinstance(frames, list) or not frames:
        raise CaptureImportError(f"{path}: field 'frames' must be a non-empty list of frames")

    kept, times, rows, bad = [], [], [], []
    for i, frame in enumerate(frames):
        loc = f"frames[{i}]"
        if not isinstance(frame, dict):
            bad.append((loc, f"expected an object with 'time' and 'weights', got {type(frame).__name__}"))
            continue
        why = numeric_row(frame.get("weights"), len(names))
        if why:
            bad.append((loc, f"weights: {why}"))
            continue
        t = frame.get("time")
        if fps is None and not (is_number(t) and np.isfinite(t)):
            bad.append((loc, f"time is {t!r}, expected seconds"))
            continue
        kept.append(i)
        times.append(t if fps is None else i / fps)
        rows.append(frame["weights"])
    dropped = raise_or_skip_bad_rows(path, bad, skip_bad_rows)
    if not rows:
        raise CaptureImportError(f"{path}: no usable frames ({len(bad)} bad)")
    locate = lambda i: f"frames[{kept[i]}]"  # noqa: E731
    t = np.asarray(times, dtype=np.float64)
    check_increasing(path, t, locate)
    values = np.asarray(rows, dtype=np.float32)
    check_value_range(path, values, names, locate)
    rate = float(fps) if fps is not None else _measured_fps(t)
    return Capture(path=path, format="beat", fps=rate, times=t - t[0], names=tuple(names), values=values,
                   start=float(t[0]), bad_rows=dropped)


def _measured_fps(times: np.ndarray) -> float:
    """The rate the time fields show (median step), for the summary; NOMINAL_FPS for one frame."""
    if times.size < 2:
        return NOMINAL_FPS
    return round(1.0 / float(np.median(np.diff(times))), 3)


def read_capture(path: Path, opts: ImportOptions) -> Capture:
    return read_beat_json(path, opts.fps, opts.skip_bad_rows)
