"""Importers of real captures into the corpus format.

Each format module reads one file into a ``Capture`` (curves at their own times, channels by
name); ``pipeline`` resamples it onto the 25 fps grid (``resampling``), pairs and aligns its
audio and writes the corpus with ``CorpusWriter``. ``docs/importers.md`` describes every rule.

    livelinkface  Live Link Face CSV (+ .wav / .mov beside it)   read_livelinkface_csv
    beat          BEAT face JSON, 60 fps                         read_beat_json
    emotalk       EmoTalk / 3D-ETF .npy, T x 52 sorted, 30 fps   read_emotalk_npy
    audio2face    NVIDIA Audio2Face blendshape JSON              read_audio2face_json
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from emodiffusion.data.importers import audio2face, beat, emotalk, livelinkface
from emodiffusion.data.importers.audio2face import read_audio2face_json
from emodiffusion.data.importers.beat import read_beat_json
from emodiffusion.data.importers.common import Capture, CaptureImportError, ImportOptions, parse_emotion_map
from emodiffusion.data.importers.emotalk import read_emotalk_npy
from emodiffusion.data.importers.livelinkface import LiveLinkTake, read_livelinkface_csv
from emodiffusion.data.importers.write_corpus import ImportReport, Reader, run_import
from emodiffusion.data.importers.resampling import grid_frame_count, resample_to_grid


@dataclass(frozen=True)
class Format:
    read: Reader
    suffix: str
    select: Callable | None = None   # leaves files out when a folder is imported (reported)


FORMATS: dict[str, Format] = {
    "livelinkface": Format(livelinkface.read_capture, livelinkface.SUFFIX, livelinkface.select_takes),
    "beat": Format(beat.read_capture, beat.SUFFIX),
    "emotalk": Format(emotalk.read_capture, emotalk.SUFFIX),
    "audio2face": Format(audio2face.read_capture, audio2face.SUFFIX),
}


def import_captures(fmt: str, inputs: Sequence[str | Path], out: str | Path, opts: ImportOptions, *,
                    force: bool = False, dry_run: bool = False, echo=print) -> ImportReport:
    """Import files or folders of one format into the corpus folder ``out``."""
    if fmt not in FORMATS:
        raise CaptureImportError(f"unknown capture format {fmt!r}; known: {', '.join(FORMATS)}")
    f = FORMATS[fmt]
    return run_import(fmt, inputs, out, opts, read=f.read, suffix=f.suffix, select=f.select,
                      force=force, dry_run=dry_run, echo=echo)


__all__ = [
    "Capture", "CaptureImportError", "FORMATS", "Format", "ImportOptions", "ImportReport", "LiveLinkTake",
    "grid_frame_count", "import_captures", "parse_emotion_map", "read_audio2face_json", "read_beat_json",
    "read_emotalk_npy", "read_livelinkface_csv", "resample_to_grid",
]
