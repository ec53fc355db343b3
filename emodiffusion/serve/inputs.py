"""The files the viewer serves: animations checked (and converted) up front, audio made playable.

The page itself reads two animation formats: the project's ARKit JSON
(``{"names": [...], "fps": 25, "frames": [[...], ...]}``, channels by NAME) and glTF binary
(.glb) with morph-target weights. Everything else the project reads is converted here into
ARKit JSON, so ``emodiffusion view`` accepts:

    .json  ARKit JSON (served as is), BEAT face JSON or NVIDIA Audio2Face JSON (converted)
    .glb   glTF binary with a morph-target animation (served as is; the page parses it)
    .npy   T x 51 in model51 order (a corpus clip), at ``npy_fps``
    .npz   arrays ``values``, ``names`` and ``fps`` (as the exporter writes them)
    .csv   Live Link Face CSV (at its own rate: 60 fps stays 60 fps)

.npy, .npz, .csv and Audio2Face JSON go through ``emodiffusion.export.readers.read_animation``,
BEAT JSON through the corpus importer, so the viewer reads them exactly as the project does;
each keeps its own frame rate (nothing is squeezed onto 25 fps).

Every error names the file and the field or line that is wrong.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from emodiffusion.blendshapes import APPLE_52, MODEL_51, BlendshapeNameError, index_map

#: Frame rate of an .npy (which states none) unless --in-fps says (the project's rate).
VIEWER_FPS = 25.0

ARKIT_JSON_FORM = '{"names": [...], "fps": 25, "frames": [[...one value per name...], ...]}'

# Audio the browser plays itself; anything else is decoded here and served as WAV.
_BROWSER_AUDIO = {".wav": "audio/wav", ".mp3": "audio/mpeg", ".ogg": "audio/ogg", ".oga": "audio/ogg",
                  ".opus": "audio/ogg", ".flac": "audio/flac", ".webm": "audio/webm", ".m4a": "audio/mp4"}


class ViewerInputError(ValueError):
    """A file the viewer cannot show; the message names the file and what was expected."""


@dataclass(frozen=True)
class ServedFile:
    """Bytes ready to send, with what the page needs to know about them."""

    path: Path          # the file the user gave
    data: bytes
    content_type: str
    kind: str           # "arkit-json", "glb" or "audio"
    note: str = ""      # what was done to it ("converted from Live Link Face CSV", ...)

    @property
    def name(self) -> str:
        return self.path.name


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def check_arkit_json(data, where: str) -> tuple[tuple[str, ...], float, int]:
    """Check a parsed ARKit JSON document; returns (names as given, fps, frame count)."""
    if not isinstance(data, dict):
        raise ViewerInputError(f"{where}: top level is a {type(data).__name__}; expected {ARKIT_JSON_FORM}")
    missing = [k for k in ("names", "fps", "frames") if k not in data]
    if missing:
        raise ViewerInputError(f"{where}: no field {', '.join(map(repr, missing))}; expected {ARKIT_JSON_FORM}")
    names = data["names"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ViewerInputError(f"{where}: field 'names' must be a non-empty list of blendshape names")
    try:
        # Every name must be an ARKit name (any casing) and appear once; missing channels are fine.
        index_map(names, APPLE_52, allow_missing=True, where=f"{where}: field 'names'")
    except BlendshapeNameError as exc:
        raise ViewerInputError(str(exc)) from None
    fps = data["fps"]
    if not _is_number(fps) or not math.isfinite(fps) or fps <= 0:
        raise ViewerInputError(f"{where}: field 'fps' is {fps!r}; expected a positive number of frames a second")
    frames = data["frames"]
    if not isinstance(frames, list) or not frames:
        raise ViewerInputError(f"{where}: field 'frames' must be a non-empty list of frames")
    for i, row in enumerate(frames):
        if not isinstance(row, list) or len(row) != len(names):
            got = f"{len(row)} values" if isinstance(row, list) else f"a {type(row).__name__}"
            raise ViewerInputError(f"{where}: frames[{i}] has {got}; expected a list of {len(names)} numbers (one per name)")
        for j, v in enumerate(row):
            if not _is_number(v) or not math.isfinite(v):
                raise ViewerInputError(f"{where}: frames[{i}][{j}] ({names[j]}) is {v!r}; expected a finite number")
    return tuple(names), float(fps), len(frames)


def arkit_json_bytes(names, fps: float, values: np.ndarray, emotion=None) -> bytes:
    """ARKit JSON for ``values`` [T, C] in ``names`` order, with the emotion track when given."""
    doc = {"names": list(names), "fps": float(fps), "frames": np.round(values.astype(np.float64), 6).tolist()}
    if emotion is not None:  # the viewer draws it under the curves (emotion_strip.js)
        from emodiffusion.export import emotion_track

        doc["emotion"] = emotion_track.to_json(emotion)
    return (json.dumps(doc, separators=(",", ":")) + "\n").encode("utf-8")


def _via_exporter(path: Path, npy_fps: float, what: str) -> ServedFile:
    """.npy, .npz, Audio2Face JSON and Live Link Face CSV: read by the export package's reader."""
    from emodiffusion.export.files import ExportError
    from emodiffusion.export.readers import read_animation

    try:
        animation = read_animation(path, fps=npy_fps if path.suffix.lower() == ".npy" else None)
    except (ExportError, ValueError) as exc:  # the importers' errors are ValueErrors too
        raise ViewerInputError(str(exc)) from None
    note = "; ".join([f"converted from {what} ({animation.fps:g} fps)", *animation.notes])
    return ServedFile(path, arkit_json_bytes(MODEL_51, animation.fps, animation.values, animation.emotion),
                      "application/json",
                      "arkit-json", note)


def _from_capture(path: Path, capture, what: str) -> ServedFile:
    """A capture read by the project's importers, on an even grid at its own rate."""
    from emodiffusion.data.importers.resampling import resample_to_grid

    values = resample_to_grid(capture.times, capture.values, capture.fps)
    return ServedFile(path, arkit_json_bytes(capture.names, capture.fps, values), "application/json",
                      "arkit-json", f"converted from {what} ({capture.fps:g} fps)")


def _read_json(path: Path) -> ServedFile:
    raw = path.read_bytes()
    try:
        data = json.loads(raw.decode("utf-8-sig"))
    except UnicodeDecodeError as exc:
        raise ViewerInputError(f"{path}: not UTF-8 text (byte {exc.start}); expected {ARKIT_JSON_FORM}") from None
    except json.JSONDecodeError as exc:
        raise ViewerInputError(f"{path}:{exc.lineno}:{exc.colno}: not valid JSON ({exc.msg})") from None
    if isinstance(data, dict) and "facsNames" in data:
        return _via_exporter(path, VIEWER_FPS, "Audio2Face JSON")
    frames = data.get("frames") if isinstance(data, dict) else None
    if isinstance(frames, list) and frames and isinstance(frames[0], dict):
        from emodiffusion.data.importers import read_beat_json

        return _from_capture(path, _importer_call(read_beat_json, path), "BEAT JSON")
    check_arkit_json(data, str(path))
    return ServedFile(path, raw, "application/json", "arkit-json")


def _importer_call(reader, path: Path):
    from emodiffusion.data.importers import CaptureImportError

    try:
        return reader(path)
    except CaptureImportError as exc:
        raise ViewerInputError(str(exc)) from None


def _read_glb(path: Path) -> ServedFile:
    data = path.read_bytes()
    # A GLB starts with the magic "glTF", version 2 and the total length (little-endian uint32s).
    if len(data) < 12 or data[:4] != b"glTF":
        raise ViewerInputError(f"{path}: not a glTF binary (the first 4 bytes are {data[:4]!r}, expected b'glTF')")
    version = int.from_bytes(data[4:8], "little")
    length = int.from_bytes(data[8:12], "little")
    if version != 2:
        raise ViewerInputError(f"{path}: glTF binary version {version}; expected 2")
    if length != len(data):
        raise ViewerInputError(f"{path}: header says {length} bytes but the file has {len(data)} (truncated?)")
    return ServedFile(path, data, "model/gltf-binary", "glb")


def load_animation(path: str | Path, *, npy_fps: float = VIEWER_FPS) -> ServedFile:
    """Read and check an animation file for the page (see the module docstring for formats)."""
    path = Path(path)
    if not path.is_file():
        raise ViewerInputError(f"{path}: no such animation file")
    if not (math.isfinite(npy_fps) and npy_fps > 0):
        raise ViewerInputError(f"--in-fps must be a positive number, got {npy_fps}")
    readers = {".json": _read_json, ".glb": _read_glb,
               ".npy": lambda p: _via_exporter(p, npy_fps, ".npy"),
               ".npz": lambda p: _via_exporter(p, npy_fps, ".npz"),
               ".csv": lambda p: _via_exporter(p, npy_fps, "Live Link Face CSV")}
    reader = readers.get(path.suffix.lower())
    if reader is None:
        raise ViewerInputError(f"{path}: unknown animation type {path.suffix!r}; expected one of {', '.join(readers)}")
    return reader(path)


def load_audio(path: str | Path) -> ServedFile:
    """Audio for the page's <audio> element: as is where the browser plays it, else decoded to WAV."""
    path = Path(path)
    if not path.is_file():
        raise ViewerInputError(f"{path}: no such audio file")
    content_type = _BROWSER_AUDIO.get(path.suffix.lower())
    if content_type is not None:
        return ServedFile(path, path.read_bytes(), content_type, "audio")
    # A .mov from Live Link Face and similar: decode the audio track with the project's loader.
    import soundfile as sf

    from emodiffusion.audio.loading import SAMPLE_RATE, AudioError
    from emodiffusion.audio.loading import load_audio as decode

    try:
        samples = decode(path)
    except AudioError as exc:
        raise ViewerInputError(str(exc)) from None
    buffer = io.BytesIO()
    sf.write(buffer, samples, SAMPLE_RATE, format="WAV", subtype="PCM_16")
    return ServedFile(path, buffer.getvalue(), "audio/wav", "audio",
                      f"decoded to {SAMPLE_RATE} Hz mono WAV")


def load_head(path: str | Path) -> ServedFile:
    """A head to show the animations on: a .glb whose morph targets carry ARKit names (any casing).

    Only the container is checked here; the page reports a head without ARKit targets.
    """
    path = Path(path)
    if not path.is_file():
        raise ViewerInputError(f"{path}: no such head file")
    if path.suffix.lower() != ".glb":
        raise ViewerInputError(f"{path}: a head must be a glTF binary (.glb), got {path.suffix!r}")
    return _read_glb(path)
