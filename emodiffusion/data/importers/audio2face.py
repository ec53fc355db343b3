"""NVIDIA Audio2Face blendshape JSON export: ``exportFps``, ``trackPath``, ``numPoses``,
``numFrames``, ``facsNames`` and ``weightMat`` (weightMat[frame][pose]).

numPoses and numFrames are checked against the data; frame i sits at i / exportFps. Joint
rotations and translations, when exported too, are not blendshapes and are not imported. The
audio is found beside the JSON by its own stem or by the file name in ``trackPath``.
"""

from __future__ import annotations

from pathlib import Path, PurePosixPath, PureWindowsPath

import numpy as np

from emodiffusion.blendshapes import MODEL_51, index_map
from emodiffusion.data.importers.common import (
    Capture, CaptureImportError, ImportOptions, check_value_range, is_number, load_json, numeric_row,
    raise_or_skip_bad_rows,
)

SUFFIX = ".json"
_REQUIRED = ("exportFps", "numPoses", "numFrames", "facsNames", "weightMat")
_WHAT = "an Audio2Face blendshape JSON export (exportFps, numPoses, numFrames, facsNames, weightMat)"


def _track_name(track) -> tuple[str, ...]:
    """The audio file name in trackPath (written on the Audio2Face machine, maybe a Windows path)."""
    if not isinstance(track, str) or not track.strip():
        return ()
    pure = PureWindowsPath(track) if "\\" in track else PurePosixPath(track)
    return (pure.name,) if pure.name else ()


def read_audio2face_json(path: str | Path, fps: float | None = None, skip_bad_rows: bool = False) -> Capture:
    """Read an Audio2Face blendshape export; ``fps`` overrides exportFps."""
    path = Path(path)
    data = load_json(path, _WHAT)
    if not isinstance(data, dict):
        raise CaptureImportError(f"{path}: top level is {type(data).__name__}; expected {_WHAT}")
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise CaptureImportError(f"{path}: missing field(s) {', '.join(missing)}; expected {_WHAT}")
    export_fps = data["exportFps"]
    if not (is_number(export_fps) and np.isfinite(export_fps) and export_fps > 0):
        raise CaptureImportError(f"{path}: field 'exportFps' is {export_fps!r}; expected a positive frame rate")
    names = data["facsNames"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise CaptureImportError(f"{path}: field 'facsNames' must be a non-empty list of blendshape names")
    index_map(names, MODEL_51, where=f"{path}: field 'facsNames'")
    num_poses, num_frames, weights = data["numPoses"], data["numFrames"], data["weightMat"]
    if not isinstance(weights, list) or not weights:
        raise CaptureImportError(f"{path}: field 'weightMat' must be a non-empty list of frames")
    if num_poses != len(names) or isinstance(num_poses, bool):
        raise CaptureImportError(f"{path}: field 'numPoses' is {num_poses!r} but facsNames has {len(names)} names")
    if num_frames != len(weights) or isinstance(num_frames, bool):
        raise CaptureImportError(f"{path}: field 'numFrames' is {num_frames!r} but weightMat has {len(weights)} rows")

    bad, kept, rows = [], [], []
    for i, row in enumerate(weights):
        why = numeric_row(row, len(names))
        if why:
            bad.append((f"weightMat[{i}]", why))
        else:
            kept.append(i)
            rows.append(row)
    dropped = raise_or_skip_bad_rows(path, bad, skip_bad_rows)
    if not rows:
        raise CaptureImportError(f"{path}: no usable frames ({len(bad)} bad)")
    values = np.asarray(rows, dtype=np.float32)
    check_value_range(path, values, names, lambda i: f"weightMat[{kept[i]}]")
    rate = float(fps or export_fps)
    t = np.asarray(kept, dtype=np.float64) / rate
    return Capture(path=path, format="audio2face", fps=rate, times=t - t[0], names=tuple(names), values=values,
                   start=float(t[0]), bad_rows=dropped, audio_names=_track_name(data.get("trackPath")))


def read_capture(path: Path, opts: ImportOptions) -> Capture:
    return read_audio2face_json(path, opts.fps, opts.skip_bad_rows)
