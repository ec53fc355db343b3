"""Readers of every animation file the project writes: .npy, .npz, ARKit JSON, Audio2Face JSON,
Live Link Face CSV and GLB (the morph-target animation ``gltf.write_glb`` writes).

Each keeps the file's own frame rate and values: nothing is resampled unless the file's frames
are unevenly spaced. A Live Link Face CSV's rate is read from its timecodes (the frame numbers
give the timecode rate; the step between rows gives the sample rate: the real takes step by 2
at 60 fps, 30 samples a second) and its timecodes are carried on the Animation, so that a
CSV -> CSV or CSV -> JSON -> CSV conversion writes the same ones back.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from emodiffusion import fileio
from emodiffusion.animation import Animation
from emodiffusion.blendshapes import LIVE_LINK_ROTATIONS, MODEL_51, NUM_CHANNELS, canonical, is_blendshape, reorder
from emodiffusion.export.files import ExportError

#: Rate of an .npy (which states none) when ``in_fps`` is not given: the project's rate.
NPY_DEFAULT_FPS = 25.0
#: Timecode rates recognised from the largest frame number (SMPTE rates and Live Link Face's).
TIMECODE_RATES = (24, 25, 30, 48, 50, 60)
SUFFIXES = (".npy", ".npz", ".json", ".csv", ".glb")


def read_animation(path, fps: float | None = None) -> Animation:
    """Read any animation file of the project. ``fps`` is the rate of an input that states none
    (.npy, 25 by default) or the timecode rate of a Live Link Face CSV; a file that states its
    rate refuses a different one."""
    path = Path(path)
    if not path.is_file():
        raise ExportError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        arr = fileio.read_npy(path)
        if arr.ndim != 2 or arr.shape[1] != NUM_CHANNELS:
            raise ExportError(f"{path}: expected a [frames, {NUM_CHANNELS}] array in model51 order, got shape "
                              f"{arr.shape} (52-column files come in several orders: convert by name first)")
        return Animation(arr.astype(np.float32), float(fps) if fps is not None else NPY_DEFAULT_FPS, None, "npy")
    if suffix == ".csv":
        return read_livelinkface(path, fps)
    readers = {".npz": _read_npz, ".json": _read_json, ".glb": _read_glb}
    if suffix not in readers:
        raise ExportError(f"{path}: unknown input type {suffix!r}; expected one of {', '.join(SUFFIXES)}")
    anim = readers[suffix](path)
    if fps is not None and float(fps) != anim.fps:
        raise ExportError(f"{path}: the file says {anim.fps:g} fps but --in-fps {fps:g} was given")
    return anim


# --------------------------------------------------------------------------- NumPy and JSON
def _read_npz(path: Path) -> Animation:
    with np.load(path, allow_pickle=False) as z:
        for key in ("values", "names", "fps"):
            if key not in z.files:
                raise ExportError(f"{path}: missing array {key!r} (has {', '.join(z.files)})")
        values = reorder(z["values"], [str(n) for n in z["names"]], where=f"{path}: names")
        rotations = z["rotations"].astype(np.float32) if "rotations" in z.files else None
        timecodes = tuple(str(t) for t in z["timecodes"]) if "timecodes" in z.files else None
        tc_fps = float(z["timecode_fps"]) if "timecode_fps" in z.files else None
        emotion = _emotion(lambda t: t.from_npz(z, str(path)))
        return Animation(values.astype(np.float32), float(z["fps"]), rotations, "npz",
                         timecodes=timecodes, timecode_fps=tc_fps, emotion=emotion)


def _emotion(read):
    """An emotion track read by ``read(export.emotion_track)``, its errors as ExportError."""
    from emodiffusion.export import emotion_track

    try:
        return read(emotion_track)
    except emotion_track.EmotionTrackError as exc:
        raise ExportError(str(exc)) from None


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
    timecodes = doc.get("timecodes")
    if timecodes is not None and (not isinstance(timecodes, list) or len(timecodes) != len(values)):
        raise ExportError(f"{path}: field 'timecodes' must list one timecode per frame ({len(values)})")
    emotion = _emotion(lambda t: t.from_json(doc["emotion"], f"{path}: emotion")) if "emotion" in doc else None
    return Animation(reorder(values, names, where=f"{path}: names"), float(_require(doc, "fps", str(path))),
                     rotations, "arkit-json", timecodes=None if timecodes is None else tuple(map(str, timecodes)),
                     timecode_fps=doc.get("timecodeFps"), emotion=emotion)


def _reorder_rotations(rot: np.ndarray, names, where: str) -> np.ndarray:
    """Columns of ``rot`` named ``names`` -> LIVE_LINK_ROTATIONS order (by name, any case)."""
    lower = [str(n).lower() for n in names]
    cols = []
    for want in LIVE_LINK_ROTATIONS:
        if lower.count(want.lower()) != 1:
            raise ExportError(f"{where}: expected each of {', '.join(LIVE_LINK_ROTATIONS)} once; got {list(names)}")
        cols.append(lower.index(want.lower()))
    return rot[:, cols]


# --------------------------------------------------------------------------- Live Link Face CSV
def timecode_rate(path: Path) -> int | None:
    """The timecode rate from the largest frame number, when the take passes a second boundary
    (so that every frame number of a second has had its chance); else None (the importer's rule)."""
    from emodiffusion.data.importers.livelinkface import parse_timecode

    seconds, frames = [], []
    for line in _lines(path)[1:]:
        tc = parse_timecode(line.split(",", 1)[0]) if line.strip() else None
        if tc is not None:
            seconds.append(tc[0])
            frames.append(math.floor(tc[1]))
    if len(set(seconds)) < 3:    # a whole second inside the take: seen its largest frame number
        return None
    top = max(frames)
    return next((r for r in TIMECODE_RATES if r > top), None)


def _lines(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8-sig", errors="replace").splitlines()


def read_livelinkface(path: Path, fps: float | None = None) -> Animation:
    """A Live Link Face CSV at its own sample rate, with its timecodes (see the module docstring)."""
    from emodiffusion.data.importers.livelinkface import read_livelinkface_csv
    from emodiffusion.export.livelinkface_csv import grid_timecodes

    take = read_livelinkface_csv(path, fps=fps if fps is not None else timecode_rate(path))
    lines = _lines(path)
    col = [c.strip().lower() for c in lines[0].split(",")].index("timecode")
    timecodes = tuple(lines[n - 1].split(",")[col].strip() for n in take.lines)
    # Steps in timecode frames, fraction included: the app's clock runs a little off the timecode's
    # (steps of 1.0015 frames), so whole frame numbers skip one now and then without a frame lost.
    steps = np.diff(take.times) * take.fps
    step = max(1, int(np.round(np.median(steps)))) if steps.size else 1
    rate = take.fps / step
    values51 = reorder(take.values, take.names, MODEL_51, where=str(path)).astype(np.float32)
    rotations = take.rotations
    notes = tuple(take.repairs)
    gaps = np.flatnonzero(np.abs(steps - step) > 0.5)
    if gaps.size:               # samples lost: onto the even grid, timecodes counted from the first
        values51, rotations = take.to_grid(rate)
        values51 = np.asarray(values51, dtype=np.float32)
        timecodes = grid_timecodes(take.start_timecode, take.fps, step, len(values51))
        notes += (f"{gaps.size} uneven step(s) between rows (first after line {take.lines[gaps[0]]}): "
                  f"resampled onto an even {rate:g} fps grid, timecodes counted from the first",)
    return Animation(values51, float(rate), None if rotations is None else np.asarray(rotations, np.float32),
                     "livelinkface-csv", timecodes=timecodes, timecode_fps=float(take.fps), notes=notes)


# --------------------------------------------------------------------------- GLB
def _accessor(doc: dict, binary: bytes, index: int, where: str) -> np.ndarray:
    try:
        acc = doc["accessors"][index]
        view = doc["bufferViews"][acc["bufferView"]]
    except (KeyError, IndexError, TypeError):
        raise ExportError(f"{where}: accessor {index} or its bufferView is missing") from None
    if acc.get("componentType") != 5126 or acc.get("type") != "SCALAR" or "sparse" in acc:
        raise ExportError(f"{where}: accessor {index}: expected float SCALAR data, as write_glb writes")
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    count = acc["count"]
    if view.get("byteStride", 4) != 4 or start + 4 * count > len(binary):
        raise ExportError(f"{where}: accessor {index} runs past the binary chunk or is interleaved")
    return np.frombuffer(binary, dtype="<f4", count=count, offset=start).astype(np.float64)


def _read_glb(path: Path) -> Animation:
    """The first morph-target ("weights") animation: its meshes' targetNames give the channels."""
    from emodiffusion.export.gltf import read_glb

    doc, binary = read_glb(path.read_bytes(), str(path))
    anims = [a for a in doc.get("animations", [])
             if any(c.get("target", {}).get("path") == "weights" for c in a.get("channels", []))]
    if not anims:
        raise ExportError(f"{path}: no morph-target (weights) animation; expected a GLB written by "
                          "emodiffusion animate/export")
    anim, columns, times = anims[0], {}, None
    for ch in anim["channels"]:
        if ch.get("target", {}).get("path") != "weights":
            continue
        sampler = anim["samplers"][ch["sampler"]]
        mesh = doc["meshes"][doc["nodes"][ch["target"]["node"]]["mesh"]]
        names = (mesh.get("extras") or {}).get("targetNames") or []
        t = _accessor(doc, binary, sampler["input"], str(path))
        w = _accessor(doc, binary, sampler["output"], str(path))
        if not names or len(w) != len(t) * len(names):
            raise ExportError(f"{path}: a weights channel's mesh has {len(names)} targetNames for "
                              f"{len(w)} values at {len(t)} times")
        times = t if times is None else times
        w = w.reshape(len(t), len(names))
        for k, name in enumerate(names):
            if is_blendshape(name) and canonical(name) in MODEL_51:
                columns.setdefault(canonical(name), w[:, k])
    missing = [n for n in MODEL_51 if n not in columns]
    if missing:
        raise ExportError(f"{path}: no morph target for {len(missing)} of the 51 channels ({', '.join(missing[:4])}"
                          f"{', ...' if len(missing) > 4 else ''}); expected a GLB written by emodiffusion")
    values = np.stack([columns[n] for n in MODEL_51], axis=1).astype(np.float32)
    return Animation(values, _glb_fps(path, times), None, "glb")


def _glb_fps(path: Path, times: np.ndarray) -> float:
    if len(times) < 2:
        return NPY_DEFAULT_FPS
    fps = (len(times) - 1) / (times[-1] - times[0])
    if abs(fps - round(fps)) < 1e-3 * fps:
        fps = float(round(fps))
    if np.max(np.abs(times - times[0] - np.arange(len(times)) / fps)) > 0.25 / fps:
        raise ExportError(f"{path}: the animation's key times are unevenly spaced; expected one key per frame")
    return float(fps)
