"""Blendshape animation files: the format registry and the JSON and NumPy writers (readers:
``export/readers.py``).

Every writer takes the model's 51 channels (``blendshapes.MODEL_51`` order, float32 [T, 51])
at ``fps`` frames a second, writes atomically through ``emodiffusion.fileio`` and refuses to
replace an existing file unless ``overwrite``.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from emodiffusion import fileio
from emodiffusion.animation import Animation, resample_linear
from emodiffusion.blendshapes import (
    APPLE_52, LIVE_LINK_ROTATIONS, MODEL_51, NUM_CHANNELS, VALUE_RANGE, VALUE_TOLERANCE, reorder,
)

ARKIT_JSON_FORMAT = "emodiffusion-arkit-blendshapes"
JSON_DECIMALS = 6            # 1e-6 of a 0..1 weight: far below what any rig shows


class ExportError(ValueError):
    """Bad input to an exporter or an unreadable animation file."""


@dataclass
class ExportResult:
    path: Path
    format: str
    frames: int
    fps: float
    notes: list[str] = field(default_factory=list)   # what the user should know (e.g. unmatched names)


# ---------------------------------------------------------------------------------------------
# Validation and resampling
# ---------------------------------------------------------------------------------------------

def validate_animation(values, fps, rotations=None, *, clip: bool = False, where: str = "values"):
    """Check shape, finiteness and range; returns (float32 values, float32 rotations or None).

    Values may overshoot 0..1 by ``VALUE_TOLERANCE`` (real captures do); beyond that it is an
    error, unless ``clip`` asks to clamp everything into 0..1 explicitly.
    """
    arr = np.asarray(values)
    if arr.ndim != 2 or arr.shape[1] != NUM_CHANNELS:
        raise ExportError(f"{where}: expected an array of shape [frames, {NUM_CHANNELS}] (model51 order), got {arr.shape}")
    if arr.shape[0] < 1:
        raise ExportError(f"{where}: the animation has no frames")
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise ExportError(f"{where}: expected real numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float32)
    bad = ~np.isfinite(arr)
    if bad.any():
        frame, channel = np.argwhere(bad)[0]
        raise ExportError(f"{where}: {int(bad.sum())} NaN/inf value(s); first at frame {frame}, channel {MODEL_51[channel]}")
    if clip:
        arr = np.clip(arr, *VALUE_RANGE)
    lo, hi = VALUE_RANGE[0] - VALUE_TOLERANCE, VALUE_RANGE[1] + VALUE_TOLERANCE
    out = (arr < lo) | (arr > hi)
    if out.any():
        frame, channel = np.argwhere(out)[0]
        raise ExportError(
            f"{where}: {int(out.sum())} value(s) outside [{lo:g}, {hi:g}]; first at frame {frame}, channel "
            f"{MODEL_51[channel]} = {arr[frame, channel]:g} (ARKit weights run 0..1; pass clip=True / --clip to clamp)")
    if not (isinstance(fps, (int, float, np.number)) and math.isfinite(fps) and fps > 0):
        raise ExportError(f"{where}: fps must be a positive number, got {fps!r}")
    rot = None
    if rotations is not None:
        rot = np.asarray(rotations, dtype=np.float32)
        if rot.shape != (arr.shape[0], len(LIVE_LINK_ROTATIONS)):
            raise ExportError(f"rotations: expected shape [{arr.shape[0]}, {len(LIVE_LINK_ROTATIONS)}] "
                              f"({', '.join(LIVE_LINK_ROTATIONS)}), got {rot.shape}")
        if not np.isfinite(rot).all():
            raise ExportError("rotations: NaN/inf values")
    return arr, rot


# ---------------------------------------------------------------------------------------------
# Writers of the simple formats
# ---------------------------------------------------------------------------------------------

def _rounded(a: np.ndarray) -> list:
    return (np.round(a.astype(np.float64), JSON_DECIMALS) + 0.0).tolist()   # + 0.0: no "-0.0"


def write_arkit_json(path, values, fps, *, rotations=None, overwrite=False, timecodes=None,
                     timecode_fps=None, emotion=None) -> list[str]:
    """{"format", "version", "fps", "names" (51 camelCase), "frames" [[51 weights], ...]}, and
    optionally "rotations", a take's "timecodes" (with "timecodeFps") and the "emotion" track."""
    doc = {"format": ARKIT_JSON_FORMAT, "version": 1, "fps": float(fps), "names": list(MODEL_51),
           "numFrames": len(values), "frames": _rounded(values)}
    if rotations is not None:
        doc["rotationNames"] = list(LIVE_LINK_ROTATIONS)
        doc["rotations"] = _rounded(rotations)
    if timecodes is not None:
        doc["timecodes"], doc["timecodeFps"] = list(timecodes), float(timecode_fps)
    if emotion is not None:
        from emodiffusion.export import emotion_track

        doc["emotion"] = emotion_track.to_json(emotion)
    fileio.write_json(path, doc, overwrite=overwrite, indent=None)
    return []


def write_audio2face_json(path, values, fps, *, rotations=None, overwrite=False, track_path: str = "") -> list[str]:
    """NVIDIA Audio2Face's blendshape export: weightMat[frame][pose] over the 52 ARKit poses."""
    values52 = reorder(values, MODEL_51, APPLE_52, fill_missing=0.0)
    doc = {"exportFps": float(fps), "trackPath": str(track_path), "numPoses": len(APPLE_52),
           "numFrames": len(values), "facsNames": list(APPLE_52), "weightMat": _rounded(values52)}
    fileio.write_json(path, doc, overwrite=overwrite, indent=None)
    notes = ["tongueOut is written as 0 (the model has no tongue channel)"]
    if rotations is not None:
        notes.append("head/eye rotations not stored: the Audio2Face JSON has no place for them")
    return notes


def write_npy(path, values, fps, *, rotations=None, overwrite=False) -> list[str]:
    fileio.write_npy(path, values.astype(np.float32), overwrite=overwrite)
    notes = [f"the .npy holds no frame rate: it is {fps:g} fps"]
    if rotations is not None:
        notes.append("head/eye rotations not stored: use .npz to keep them")
    return notes


def write_npz(path, values, fps, *, rotations=None, overwrite=False, timecodes=None, timecode_fps=None,
              emotion=None) -> list[str]:
    arrays = {"values": values.astype(np.float32), "names": np.array(MODEL_51), "fps": np.float64(fps)}
    if rotations is not None:
        arrays["rotations"] = rotations.astype(np.float32)
        arrays["rotation_names"] = np.array(LIVE_LINK_ROTATIONS)
    if timecodes is not None:
        arrays["timecodes"], arrays["timecode_fps"] = np.array(timecodes), np.float64(timecode_fps)
    if emotion is not None:
        from emodiffusion.export import emotion_track

        arrays.update(emotion_track.to_npz(emotion))
    with fileio.atomic_path(path, overwrite=overwrite) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    return []


# ---------------------------------------------------------------------------------------------
# The registry
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FormatSpec:
    name: str
    suffixes: tuple[str, ...]
    writer: str                      # "module:function", imported when used
    description: str
    options: tuple[str, ...] = ()    # extra keyword options the writer takes
    default_fps: float | None = None  # the rate written when the input's is not in native_fps
    native_fps: tuple[float, ...] = ()  # rates kept as they are (empty: any)
    timecodes: bool = False          # stores a take's timecodes


FORMATS: dict[str, FormatSpec] = {f.name: f for f in (
    FormatSpec("arkit-json", (".json",), f"{__name__}:write_arkit_json", "ARKit JSON: names, fps, frames",
               timecodes=True),
    FormatSpec("audio2face-json", (".json",), f"{__name__}:write_audio2face_json",
               "NVIDIA Audio2Face blendshape JSON (weightMat[frame][pose])", options=("track_path",)),
    FormatSpec("npy", (".npy",), f"{__name__}:write_npy", "NumPy .npy, frames x 51 (model51 order)"),
    FormatSpec("npz", (".npz",), f"{__name__}:write_npz", "NumPy .npz: values, names, fps (+ rotations)",
               timecodes=True),
    FormatSpec("livelinkface-csv", (".csv",), "emodiffusion.export.livelinkface_csv:write_livelinkface_csv",
               "Live Link Face CSV as the iPhone app writes it", options=("timecode_start",),
               default_fps=60.0, native_fps=(30.0, 60.0), timecodes=True),
    FormatSpec("glb", (".glb",), "emodiffusion.export.gltf:write_glb",
               "glTF 2.0 binary: the built-in head, or your own head (--head) animated by morph-target weights",
               options=("head",)),
)}


def format_for_path(path) -> str:
    """The format implied by a file name's suffix: .json is the project's ARKit JSON unless
    ``--format audio2face-json`` (a2f) says otherwise."""
    suffix = Path(path).suffix.lower()
    matches = [f.name for f in FORMATS.values() if suffix in f.suffixes]
    if matches:
        return matches[0]
    raise ExportError(f"{path}: cannot tell the format from the suffix {suffix!r}; "
                      f"name one of {', '.join(FORMATS)} (--format)")


EMOTION_FORMATS = ("arkit-json", "npz")   # the formats that carry an emotion track


def export_animation(values51, fps, path, format: str | None = None, *, rotations=None, overwrite: bool = False,
                     out_fps: float | None = None, clip: bool = False, timecodes=None, timecode_fps=None, emotion=None,
                     **opts) -> ExportResult:
    """Write a [T, 51] animation (model51 order) at ``fps`` to ``path`` in ``format``.

    ``format`` None takes it from the suffix. The input's rate is kept unless ``out_fps`` asks for
    another (linear resampling) or the format has native rates that exclude it (the Live Link
    Face CSV: 30 or 60, 60 by default). ``rotations`` [T, 9] are head and eye rotations and
    ``timecodes`` (at ``timecode_fps``) a take's own, for the formats that carry them. ``opts``
    are the format's own options (``track_path`` for audio2face-json, ``timecode_start`` for
    livelinkface-csv, ``head`` for glb).
    ``emotion`` (an animation.EmotionTrack) is written by arkit-json and npz; other formats say
    in a note that they leave it out.
    """
    name = format if format is not None else format_for_path(path)
    if name not in FORMATS:
        raise ExportError(f"unknown export format {name!r}; known: {', '.join(FORMATS)}")
    spec = FORMATS[name]
    unknown = sorted(set(opts) - set(spec.options))
    if unknown:
        known = ", ".join(spec.options) or "none"
        raise ExportError(f"format {name}: unknown option(s) {', '.join(unknown)} (it takes: {known})")
    values, rot = validate_animation(values51, fps, rotations, clip=clip)
    if out_fps is not None:
        target_fps = float(out_fps)
    elif spec.native_fps and float(fps) not in spec.native_fps:
        target_fps = spec.default_fps
    else:
        target_fps = float(fps)
    if not (math.isfinite(target_fps) and target_fps > 0):
        raise ExportError(f"--fps must be a positive number, got {out_fps!r}")
    notes = []
    if target_fps != float(fps):
        values = resample_linear(values, float(fps), target_fps)
        rot = resample_linear(rot, float(fps), target_fps) if rot is not None else None
        notes.append(f"resampled from {fps:g} to {target_fps:g} fps (linear)")
        if timecodes is not None:
            from emodiffusion.export.livelinkface_csv import retime

            timecodes, timecode_fps = retime(timecodes, timecode_fps, target_fps, len(values)), target_fps
    if timecodes is not None and spec.timecodes and "timecode_start" not in opts:
        opts["timecodes"] = timecodes
        if name != "livelinkface-csv":
            opts["timecode_fps"] = timecode_fps
    elif timecodes is not None and not spec.timecodes:
        notes.append(f"the take's timecodes are not stored: {name} has no place for them")
    fileio.check_writable(path, overwrite)   # refuse before any work
    module_name, func_name = spec.writer.split(":")
    writer = getattr(importlib.import_module(module_name), func_name)
    if emotion is not None and name in EMOTION_FORMATS:
        opts = {**opts, "emotion": emotion}
    elif emotion is not None:
        notes.append(f"emotion track not stored: {name} has no place for it (use json or npz)")
    notes += writer(Path(path), values, target_fps, rotations=rot, overwrite=overwrite, **opts)
    return ExportResult(Path(path), name, len(values), target_fps, notes)


def write_animation(anim: Animation, path, format: str | None = None, **kwargs) -> ExportResult:
    """``export_animation`` of an Animation, carrying its rotations, timecodes and emotion track."""
    return export_animation(anim.values, anim.fps, path, format, rotations=anim.rotations,
                            timecodes=anim.timecodes, timecode_fps=anim.timecode_fps, emotion=anim.emotion,
                            **kwargs)
