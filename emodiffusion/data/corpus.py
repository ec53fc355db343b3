"""The corpus format: a folder with a manifest of clips, their audio and their blendshapes.

    corpus/
      corpus.json          {"format": "emodiffusion-corpus", "version": 1, "fps": 25,
                            "sample_rate": 16000, "channels": [51 names], "name": ..., ...}
      clips.jsonl          one ClipRecord per line
      audio/<id>.wav       16 kHz mono (WAV or FLAC)
      blendshapes/<id>.npy float32, frames x 51 (model51 order), 25 fps
      rotations/<id>.npy   optional float32, frames x 9 (head yaw/pitch/roll, eyes)

Paths in the manifest are relative to the corpus folder. ``docs/corpus-format.md`` has the
field-by-field description.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from emodiffusion import fileio
from emodiffusion.blendshapes import MODEL_51, NUM_CHANNELS
from emodiffusion.emotions import normalize_emotion
from emodiffusion.timing import FPS, SAMPLE_RATE

FORMAT_NAME = "emodiffusion-corpus"
FORMAT_VERSION = 1
MANIFEST = "clips.jsonl"
METADATA = "corpus.json"
SPLITS = ("train", "val", "test")


class CorpusError(ValueError):
    pass


@dataclass
class ClipRecord:
    """One clip of a corpus (one line of clips.jsonl)."""

    id: str
    audio: str                      # path relative to the corpus folder
    blendshapes: str                # path relative to the corpus folder, .npy T x 51
    fps: float
    frames: int
    duration: float                 # seconds of audio
    split: str                      # train / val / test
    emotion: str | None = None      # one of emotions.EMOTIONS, or None
    intensity: float | None = None  # 0..1 (the synthetic corpus uses 0.5 and 1.0), None if unknown
    speaker: str | None = None
    language: str | None = None     # BCP-47-ish code: en, cmn, es, de, ...
    text: str | None = None
    rotations: str | None = None    # optional .npy T x 9
    # Clips whose emotion changes: [[start_frame, end_frame, emotion, intensity], ...]
    emotion_segments: list | None = None
    source: str | None = None       # where it came from (file, generator)
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        d = asdict(self)
        return {k: v for k, v in d.items() if v is not None and not (k == "extra" and not v)}

    @classmethod
    def from_json(cls, d: dict, *, where: str = "") -> "ClipRecord":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise CorpusError(f"{where}: unknown field(s) {', '.join(sorted(unknown))}")
        required = ("id", "audio", "blendshapes", "fps", "frames", "duration", "split")
        missing = [k for k in required if k not in d]
        if missing:
            raise CorpusError(f"{where}: missing field(s) {', '.join(missing)}")
        rec = cls(**d)
        if rec.split not in SPLITS:
            raise CorpusError(f"{where}: field 'split' is {rec.split!r}; expected one of {', '.join(SPLITS)}")
        try:
            rec.emotion = normalize_emotion(rec.emotion)
        except ValueError as exc:
            raise CorpusError(f"{where}: field 'emotion': {exc}") from None
        return rec


def read_metadata(root: str | Path) -> dict:
    root = Path(root)
    path = root / METADATA
    if not path.exists():
        raise CorpusError(f"{root}: not a corpus folder (no {METADATA})")
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CorpusError(f"{path}: not valid JSON ({exc})") from None
    if meta.get("format") != FORMAT_NAME:
        raise CorpusError(f"{path}: field 'format' is {meta.get('format')!r}; expected {FORMAT_NAME!r}")
    return meta


def read_manifest(root: str | Path) -> list[ClipRecord]:
    """All records of a corpus; any malformed line raises with its line number."""
    root = Path(root)
    read_metadata(root)
    path = root / MANIFEST
    if not path.exists():
        raise CorpusError(f"{root}: no {MANIFEST}")
    records = []
    seen: dict[str, int] = {}
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        where = f"{path}:{lineno}"
        try:
            d = json.loads(line)
        except json.JSONDecodeError as exc:
            raise CorpusError(f"{where}: not valid JSON ({exc})") from None
        if not isinstance(d, dict):
            raise CorpusError(f"{where}: expected a JSON object")
        rec = ClipRecord.from_json(d, where=where)
        if rec.id in seen:
            raise CorpusError(f"{where}: clip id {rec.id!r} already used on line {seen[rec.id]}")
        seen[rec.id] = lineno
        records.append(rec)
    return records


class Corpus:
    """A corpus folder opened for reading."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.meta = read_metadata(self.root)
        self.records = read_manifest(self.root)

    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[ClipRecord]:
        return iter(self.records)

    def split(self, name: str) -> list[ClipRecord]:
        if name not in SPLITS:
            raise CorpusError(f"unknown split {name!r}; expected one of {', '.join(SPLITS)}")
        return [r for r in self.records if r.split == name]

    def path(self, rel: str) -> Path:
        return self.root / rel

    def load_blendshapes(self, rec: ClipRecord) -> np.ndarray:
        return fileio.read_npy(self.path(rec.blendshapes)).astype(np.float32, copy=False)

    def load_audio(self, rec: ClipRecord) -> np.ndarray:
        from emodiffusion.audio.loading import load_audio

        return load_audio(self.path(rec.audio), self.meta.get("sample_rate", SAMPLE_RATE))

    def load_rotations(self, rec: ClipRecord) -> np.ndarray | None:
        if rec.rotations is None:
            return None
        return fileio.read_npy(self.path(rec.rotations)).astype(np.float32, copy=False)


class CorpusWriter:
    """Writes a corpus folder clip by clip; the manifest is written atomically on close.

    Refuses a folder that already holds a corpus unless ``overwrite``.
    """

    def __init__(self, root: str | Path, *, name: str = "", overwrite: bool = False, **meta):
        self.root = Path(root)
        if (self.root / METADATA).exists() and not overwrite:
            raise fileio.OutputExistsError(f"{self.root}: already holds a corpus (pass --force to replace it)")
        self.overwrite = overwrite
        self.root.mkdir(parents=True, exist_ok=True)
        self.meta = {
            "format": FORMAT_NAME, "version": FORMAT_VERSION, "fps": FPS, "sample_rate": SAMPLE_RATE,
            "channels": list(MODEL_51), "name": name, **meta,
        }
        self.records: list[ClipRecord] = []

    def add(
        self,
        clip_id: str,
        audio: np.ndarray,
        blendshapes: np.ndarray,
        *,
        split: str,
        rotations: np.ndarray | None = None,
        **fields_,
    ) -> ClipRecord:
        """Write one clip's files and remember its record. ``audio`` is 16 kHz mono float."""
        if any(r.id == clip_id for r in self.records):
            raise CorpusError(f"clip id {clip_id!r} added twice")
        bs = np.asarray(blendshapes, dtype=np.float32)
        if bs.ndim != 2 or bs.shape[1] != NUM_CHANNELS:
            raise CorpusError(f"clip {clip_id}: blendshapes must be frames x {NUM_CHANNELS}, got {bs.shape}")
        rec = self.add_files(clip_id, split=split, frames=bs.shape[0],
                             duration=len(audio) / self.meta["sample_rate"], **fields_)
        audio = np.asarray(audio, dtype=np.float32)
        if audio.ndim != 1 or not np.all(np.isfinite(audio)) or np.abs(audio).max(initial=0.0) > 1.0:
            raise CorpusError(f"clip {clip_id}: audio must be mono, finite and within [-1, 1] "
                              "(normalise before writing; refusing to clip)")
        fileio.write_wav(self.root / rec.audio, audio, self.meta["sample_rate"], overwrite=self.overwrite)
        fileio.write_npy(self.root / rec.blendshapes, bs, overwrite=self.overwrite)
        if rotations is not None:
            rot = np.asarray(rotations, dtype=np.float32)
            if rot.shape != (bs.shape[0], 9):
                raise CorpusError(f"clip {clip_id}: rotations must be {bs.shape[0]} x 9, got {rot.shape}")
            rec.rotations = f"rotations/{clip_id}.npy"
            fileio.write_npy(self.root / rec.rotations, rot, overwrite=self.overwrite)
        return rec

    def add_files(self, clip_id: str, *, split: str, frames: int, duration: float, **fields_) -> ClipRecord:
        """Register a clip whose files the caller writes at the standard paths (for worker pools)."""
        rec = ClipRecord(
            id=clip_id, audio=f"audio/{clip_id}.wav", blendshapes=f"blendshapes/{clip_id}.npy",
            fps=self.meta["fps"], frames=int(frames), duration=float(duration), split=split, **fields_,
        )
        ClipRecord.from_json(rec.to_json(), where=f"clip {clip_id}")  # same checks as on reading
        self.records.append(rec)
        return rec

    def add_record(self, rec: ClipRecord) -> None:
        if any(r.id == rec.id for r in self.records):
            raise CorpusError(f"clip id {rec.id!r} added twice")
        self.records.append(rec)

    def close(self) -> Path:
        lines = "".join(json.dumps(r.to_json(), ensure_ascii=False) + "\n" for r in self.records)
        fileio.write_text(self.root / MANIFEST, lines, overwrite=True)
        fileio.write_json(self.root / METADATA, self.meta, overwrite=True)
        return self.root

    def __enter__(self) -> "CorpusWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()


def frames_for_duration(duration: float, fps: float = FPS) -> int:
    """Animation frames that cover ``duration`` seconds of audio (frame k sits at k / fps)."""
    return int(round(duration * fps))


def iter_records(paths: Iterable[str | os.PathLike]) -> Iterator[tuple[Corpus, ClipRecord]]:
    for p in paths:
        c = Corpus(p)
        for r in c:
            yield c, r
