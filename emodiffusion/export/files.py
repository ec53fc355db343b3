"""Blendshape animation files: the format registry, the JSON and NumPy writers, and readers.

Every writer takes the model's 51 channels (``blendshapes.MODEL_51`` order, float32 [T, 51])
at ``fps`` frames a second, writes atomically through ``emodiffusion.fileio`` and refuses to
replace an existing file unless ``overwrite``.
"""

from __future__ import annotations

import importlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from emodiffusion import fileio
from emodiffusion.animation import Animation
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


def resample_linear(values: np.ndarray, fps_in: float, fps_out: float, frames_out: int | None = None) -> np.ndarray:
    """Linear interpolation of [T, C] curves from ``fps_in`` onto the grid t = k / fps_out.

    The new grid starts at 0 and covers the whole clip: when the old last frame falls between
    two new samples, the last new sample (less than one new frame later) holds the final value,
    so that the animation never ends before the audio does. ``frames_out`` sets the length
    instead (the inference pipeline sizes it from the audio); values are held past the ends.
    """
    values = np.asarray(values)
    if fps_in == fps_out and frames_out in (None, len(values)):
        return values.copy()
    duration = (len(values) - 1) / fps_in
    n_out = frames_out if frames_out is not None else int(math.ceil(duration * fps_out - 1e-6)) + 1
    t_in = np.arange(len(values)) / fps_in
    t_out = np.arange(n_out) / fps_out
    out = np.empty((n_out, values.shape[1]), dtype=values.dtype)
    for c in range(values.shape[1]):
        out[:, c] = np.interp(t_out, t_in, values[:, c])
    return out


# ---------------------------------------------------------------------------------------------
# Writers of the simple formats
# ---------------------------------------------------------------------------------------------

def _rounded(a: np.ndarray) -> list:
    return (np.round(a.astype(np.float64), JSON_DECIMALS) + 0.0).tolist()   # + 0.0: no "-0.0"


def write_arkit_json(path, values, fps, *, rotations=None, overwrite=False, emotion=None) -> list[str]:
    """{"format", "version", "fps", "names" (51 camelCase), "frames" [[51 weights], ...]}."""
    doc = {"format": ARKIT_JSON_FORMAT, "version": 1, "fps": float(fps), "names": list(MODEL_51),
           "numFrames": len(values), "frames": _rounded(values)}
    if rotations is not None:
        doc["rotationNames"] = list(LIVE_LINK_ROTATIONS)
        doc["rotations"] = _rounded(rotations)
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


def write_npz(path, values, fps, *, rotations=None, overwrite=False, emotion=None) -> list[str]:
    arrays = {"values": values.astype(np.float32), "names": np.array(MODEL_51), "fps": np.float64(fps)}
    if rotations is not None:
        arrays["rotations"] = rotations.astype(np.float32)
        arrays["rotation_names"] = np.array(LIVE_LINK_ROTATIONS)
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
    default_fps: float | None = None  # a fixed output rate (None: keep the input's)
    allowed_fps: tuple[float, ...] = ()


FORMATS: dict[str, FormatSpec] = {f.name: f for f in (
    FormatSpec("arkit-json", (".json",), f"{__name__}:write_arkit_json", "ARKit JSON: names, fps, frames"),
    FormatSpec("audio2face-json", (".json",), f"{__name__}:write_audio2face_json",
               "NVIDIA Audio2Face blendshape JSON (weightMat[frame][pose])", options=("track_path",)),
    FormatSpec("npy", (".npy",), f"{__name__}:write_npy", "NumPy .npy, frames x 51 (model51 order)"),
    FormatSpec("npz", (".npz",), f"{__name__}:write_npz", "NumPy .npz: values, names, fps (+ rotations)"),
    FormatSpec("livelinkface-csv", (".csv",), "emodiffusion.export.livelinkface_csv:write_livelinkface_csv",
               "Live Link Face CSV as the iPhone app writes it", options=("timecode_start",),
               default_fps=60.0, allowed_fps=(30.0, 60.0)),
    FormatSpec("glb", (".glb",), "emodiffusion.export.gltf:write_glb",
               "glTF 2.0 binary: the built-in head, or your own head (--head) animated by morph-target weights",
               options=("head",)),
)}


def format_for_path(path) -> str:
    """The format implied by a file name's suffix; .json is ambiguous and must be named."""
    suffix = Path(path).suffix.lower()
    matches = [f.name for f in FORMATS.values() if suffix in f.suffixes]
    if len(matches) == 1:
        return matches[0]
    if matches:
        raise ExportError(f"{path}: {suffix} could be {' or '.join(matches)}; name the format (--format)")
    raise ExportError(f"{path}: cannot tell the format from the suffix {suffix!r}; "
                      f"name one of {', '.join(FORMATS)} (--format)")


EMOTION_FORMATS = ("arkit-json", "npz")   # the formats that carry an emotion track


def export_animation(values51, fps, path, format: str | None = None, *, rotations=None, overwrite: bool = False,
                     out_fps: float | None = None, clip: bool = False, emotion=None, **opts) -> ExportResult:
    """Write a [T, 51] animation (model51 order) at ``fps`` to ``path`` in ``format``.

    ``format`` None takes it from the suffix. ``out_fps`` resamples (linear) onto another rate;
    the Live Link Face CSV defaults to 60 (30 allowed). ``rotations`` [T, 9] are head and eye
    rotations for the formats that carry them. ``opts`` are the format's own options
    (``track_path`` for audio2face-json, ``timecode_start`` for livelinkface-csv, ``head`` for glb).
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
    target_fps = float(out_fps) if out_fps is not None else (spec.default_fps or float(fps))
    if spec.allowed_fps and target_fps not in spec.allowed_fps:
        raise ExportError(f"format {name}: frame rate {target_fps:g} not supported; use one of "
                          f"{', '.join(f'{r:g}' for r in spec.allowed_fps)}")
    if not (math.isfinite(target_fps) and target_fps > 0):
        raise ExportError(f"output fps must be a positive number, got {out_fps!r}")
    notes = []
    if target_fps != float(fps):
        values = resample_linear(values, float(fps), target_fps)
        rot = resample_linear(rot, float(fps), target_fps) if rot is not None else None
        notes.append(f"resampled from {fps:g} to {target_fps:g} fps (linear)")
    fileio.check_writable(path, overwrite)   # refuse before any work
    module_name, func_name = spec.writer.split(":")
    writer = getattr(importlib.import_module(module_name), func_name)
    if emotion is not None and name in EMOTION_FORMATS:
        opts = {**opts, "emotion": emotion}
    elif emotion is not None:
        notes.append(f"emotion track not stored: {name} has no place for it (use json or npz)")
    notes += writer(Path(path), values, target_fps, rotations=rot, overwrite=overwrite, **opts)
    return ExportResult(Path(path), name, len(values), target_fps, notes)


# ---------------------------------------------------------------------------------------------
# Readers (the inputs of ``emodiffusion export``)
# ---------------------------------------------------------------------------------------------

def _json_matrix(rows, width: int, where: str) -> np.ndarray:
    if not isinstance(rows, list) or not rows:
        raise ExportError(f"{where}: expected a non-empty list of frames")
    for i, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != width:
            got = len(row) if isinstance(row, list) else type(row).__name__
            raise ExportError(f"{where}[{i}]: expected {width} numbers, got {got}")
    try:
        return np.array(rows, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise ExportError(f"{where}: non-numeric value ({e})") from None


def _require(doc: dict, key: str, where: str):
    if key not in doc:
        raise ExportError(f"{where}: missing field {key!r}")
    return doc[key]


def _read_json(path: Path) -> Animation:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ExportError(f"{path}: not valid JSON (line {e.lineno}: {e.msg})") from None
    if not isinstance(doc, dict):
        raise ExportError(f"{path}: expected a JSON object")
    if "weightMat" in doc:       # Audio2Face
        names = _require(doc, "facsNames", str(path))
        values = _json_matrix(doc["weightMat"], len(names), f"{path}: weightMat")
        for key, expected in (("numFrames", len(values)), ("numPoses", len(names))):
            if key in doc and doc[key] != expected:
                raise ExportError(f"{path}: {key} is {doc[key]} but the data has {expected}")
        return Animation(reorder(values, names, where=f"{path}: facsNames"),
                         float(_require(doc, "exportFps", str(path))), None, "audio2face-json")
    names = _require(doc, "names", str(path))
    values = _json_matrix(_require(doc, "frames", str(path)), len(names), f"{path}: frames")
    rotations = None
    if "rotations" in doc:
        rot = _json_matrix(doc["rotations"], len(LIVE_LINK_ROTATIONS), f"{path}: rotations")
        if len(rot) != len(values):
            raise ExportError(f"{path}: {len(rot)} rotation frames but {len(values)} frames")
        rotations = _reorder_rotations(rot, _require(doc, "rotationNames", str(path)), f"{path}: rotationNames")
    emotion = None
    if "emotion" in doc:
        from emodiffusion.export import emotion_track

        try:
            emotion = emotion_track.from_json(doc["emotion"], f"{path}: emotion")
        except emotion_track.EmotionTrackError as exc:
            raise ExportError(str(exc)) from None
    return Animation(reorder(values, names, where=f"{path}: names"), float(_require(doc, "fps", str(path))),
                     rotations, "arkit-json", emotion=emotion)


def _reorder_rotations(rot: np.ndarray, names, where: str) -> np.ndarray:
    """Columns of ``rot`` named ``names`` -> LIVE_LINK_ROTATIONS order (by name, any case)."""
    lower = [str(n).lower() for n in names]
    cols = []
    for want in LIVE_LINK_ROTATIONS:
        if lower.count(want.lower()) != 1:
            raise ExportError(f"{where}: expected each of {', '.join(LIVE_LINK_ROTATIONS)} once; got {list(names)}")
        cols.append(lower.index(want.lower()))
    return rot[:, cols]


def read_animation(path, fps: float | None = None) -> Animation:
    """Read a blendshape file of the project: .npy (T x 51, ``fps`` default 25), .npz, an ARKit
    or Audio2Face JSON, or a Live Link Face CSV (resampled onto the 25 fps grid)."""
    path = Path(path)
    if not path.is_file():
        raise ExportError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        arr = fileio.read_npy(path)
        if arr.ndim != 2 or arr.shape[1] != NUM_CHANNELS:
            raise ExportError(f"{path}: expected a [frames, {NUM_CHANNELS}] array in model51 order, got shape "
                              f"{arr.shape} (52-column files come in several orders: convert by name first)")
        return Animation(arr.astype(np.float32), float(fps) if fps is not None else 25.0, None, "npy")
    if suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            for key in ("values", "names", "fps"):
                if key not in z.files:
                    raise ExportError(f"{path}: missing array {key!r} (has {', '.join(z.files)})")
            values = reorder(z["values"], [str(n) for n in z["names"]], where=f"{path}: names")
            rotations = z["rotations"] if "rotations" in z.files else None
            file_fps = float(z["fps"])
            from emodiffusion.export import emotion_track

            try:
                emotion = emotion_track.from_npz(z, str(path))
            except emotion_track.EmotionTrackError as exc:
                raise ExportError(str(exc)) from None
        _check_fps_option(path, fps, file_fps)
        return Animation(values.astype(np.float32), file_fps, rotations, "npz", emotion=emotion)
    if suffix == ".json":
        anim = _read_json(path)
        _check_fps_option(path, fps, anim.fps)
        return anim
    if suffix == ".csv":
        from emodiffusion.data.importers.livelinkface import read_livelinkface_csv

        take = read_livelinkface_csv(path, fps=fps)
        values, rotations = take.to_grid(25)
        return Animation(np.asarray(values, dtype=np.float32), 25.0,
                         None if rotations is None else np.asarray(rotations, dtype=np.float32), "livelinkface-csv")
    raise ExportError(f"{path}: unknown input type {suffix!r}; expected .npy, .npz, .json or .csv")


def _check_fps_option(path: Path, given: float | None, stored: float) -> None:
    if given is not None and float(given) != stored:
        raise ExportError(f"{path}: the file says {stored:g} fps but --fps {given:g} was given")
