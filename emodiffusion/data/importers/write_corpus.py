"""The import itself: pair each capture with its audio, put both on the 25 fps grid, check every
input, and only then write the corpus (a failed import writes nothing)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from emodiffusion.audio.loading import AudioError, load_audio
from emodiffusion.blendshapes import MODEL_51, BlendshapeNameError, reorder
from emodiffusion.data.corpus import FPS, METADATA, SAMPLE_RATE, ClipRecord, CorpusError, CorpusWriter
from emodiffusion.data.importers.common import (
    Capture, CaptureImportError, ImportOptions, resolve_emotion, safe_clip_id,
)
from emodiffusion.data.importers.resampling import gap_frames, resample_to_grid
from emodiffusion.fileio import OutputExistsError
from emodiffusion.timing import SAMPLES_PER_FRAME


#: Audio files looked for beside a capture, in order of preference.
AUDIO_SUFFIXES = (".wav", ".flac", ".mp3", ".m4a", ".ogg", ".mov", ".mp4")
#: Live Link Face names its CSVs <Slate>_<Take>_<Subject>[_cal|_raw|_neutral].csv; the .mov has no suffix.
TAKE_VARIANTS = ("_cal", "_raw", "_neutral")

#: Prepared clips (with their audio) are kept between the check and the write up to this much audio;
#: beyond it they are prepared again when written, to bound memory.
_KEEP_SAMPLES = SAMPLE_RATE * 60 * 30

#: Errors that mean "this input cannot be imported" (anything else is a bug and propagates).
INPUT_ERRORS = (CaptureImportError, AudioError, BlendshapeNameError, CorpusError)

Reader = Callable[[Path, ImportOptions], Capture]


def strip_take_variant(stem: str) -> str:
    for suffix in TAKE_VARIANTS:
        if stem.lower().endswith(suffix):
            return stem[: -len(suffix)]
    return stem


def find_audio(anim: Path, anim_suffix: str, hinted: Sequence[str] = ()) -> Path:
    """The audio of a capture: <stem>.<audio suffix> beside it (also without _cal/_raw/_neutral),
    then a file the capture names itself (``hinted``), then the only audio file of a folder that
    holds only this one capture."""
    folder = anim.parent
    entries = {p.name.lower(): p for p in folder.iterdir() if p.is_file()}
    stems = list(dict.fromkeys([anim.stem, strip_take_variant(anim.stem)]))
    wanted = [s + suffix for s in stems for suffix in AUDIO_SUFFIXES] + list(hinted)
    for name in wanted:
        if name.lower() in entries:
            return entries[name.lower()]
    audio_files = [p for p in entries.values() if p.suffix.lower() in AUDIO_SUFFIXES]
    captures = [p for p in entries.values() if p.suffix.lower() == anim_suffix]
    if len(audio_files) == 1 and len(captures) == 1:
        return audio_files[0]
    looked = ", ".join(wanted[:3] + ["..."])
    raise CaptureImportError(
        f"{anim}: no audio found beside it (looked for {looked} in {folder}); pass --audio FILE, "
        "or --no-audio to write silence (marked extra.audio = 'none')")


def align_audio(samples: np.ndarray, offset: float, frames: int, *, audio: Path, anim: Path) -> tuple[np.ndarray, dict]:
    """Audio for ``frames`` grid frames: sample 0 at the first frame, exactly frames x 640 samples.

    ``offset`` is where the first frame sits on the audio's clock (seconds; negative pads leading
    silence). The audio must reach the last frame's time; up to one frame (40 ms) of silence
    completes that frame, and audio after it is cut. Both are recorded in the returned notes.
    """
    notes: dict = {}
    shift = int(round(offset * SAMPLE_RATE))
    if shift > 0:
        if shift >= samples.size:
            raise CaptureImportError(
                f"{audio}: the first frame of {anim.name} sits at {offset:.3f} s on the audio's clock, "
                f"but the audio is only {samples.size / SAMPLE_RATE:.3f} s long")
        samples = samples[shift:]
        notes["audio_offset_s"] = round(shift / SAMPLE_RATE, 6)
    elif shift < 0:
        samples = np.concatenate([np.zeros(-shift, np.float32), samples])
        notes["audio_lead_silence_s"] = round(-shift / SAMPLE_RATE, 6)
    need = frames * SAMPLES_PER_FRAME
    last_frame_sample = (frames - 1) * SAMPLES_PER_FRAME
    if samples.size <= last_frame_sample:
        raise CaptureImportError(
            f"{audio}: {samples.size / SAMPLE_RATE:.3f} s of audio from the first frame on, but "
            f"{anim.name} animates {last_frame_sample / SAMPLE_RATE:.3f} s; expected audio at least as "
            "long as the animation (wrong pairing? see --audio and --audio-offset)")
    if samples.size < need:
        notes["audio_padded_s"] = round((need - samples.size) / SAMPLE_RATE, 6)
        samples = np.concatenate([samples, np.zeros(need - samples.size, np.float32)])
    elif samples.size > need:
        notes["audio_trimmed_s"] = round((samples.size - need) / SAMPLE_RATE, 6)
        samples = samples[:need]
    peak = float(np.abs(samples).max(initial=0.0))
    if peak > 1.0:  # resampling a full-scale recording overshoots a little; the corpus wants [-1, 1]
        gain = 0.999 / peak
        samples = samples * np.float32(gain)
        notes["audio_gain"] = round(gain, 6)
    return samples.astype(np.float32), notes


_AUDIO_NOTES = {
    "audio_offset_s": "{:g} s cut before the first frame",
    "audio_lead_silence_s": "{:g} s of silence put before the audio",
    "audio_padded_s": "{:g} s of silence added to finish the last frame",
    "audio_trimmed_s": "{:g} s cut after the last frame",
    "audio_gain": "scaled by {:g} to stay within [-1, 1]",
}


@dataclass
class PreparedClip:
    """One clip ready to write, plus what the summary line says about it."""

    clip_id: str
    source: Path
    blendshapes: np.ndarray              # float32 [T, 51] model51 order, 25 fps
    rotations: np.ndarray | None         # float32 [T, 9]
    audio: np.ndarray                    # float32 [T * 640] at 16 kHz
    emotion: str | None
    extra: dict
    summary: str
    skipped_rows: int = 0

    @property
    def frames(self) -> int:
        return int(self.blendshapes.shape[0])


def prepare_clip(capture: Capture, opts: ImportOptions, clip_id: str, anim_suffix: str) -> PreparedClip:
    where = str(capture.path)
    values51 = reorder(capture.values, capture.names, MODEL_51, where=where)  # by name; tongueOut dropped
    blendshapes = resample_to_grid(capture.times, values51, FPS)
    rotations = None if capture.rotations is None else resample_to_grid(capture.times, capture.rotations, FPS)
    frames = blendshapes.shape[0]
    extra: dict = {"importer": capture.format, "source_fps": capture.fps, "source_frames": int(capture.times.size)}
    if capture.bad_rows:
        extra["skipped_rows"] = len(capture.bad_rows)
    gaps = gap_frames(capture.times, FPS)
    if gaps:
        extra["gaps"] = gaps  # grid frames interpolated across stretches without a measured sample
    if capture.repairs:
        extra["repairs"] = list(capture.repairs)
    emotion = resolve_emotion(capture.path, opts)
    if opts.no_audio:
        audio = np.zeros(frames * SAMPLES_PER_FRAME, np.float32)
        extra["audio"] = "none"
        audio_text = "no audio (silence written)"
    else:
        audio_path = opts.audio or find_audio(capture.path, anim_suffix, capture.audio_names)
        samples = load_audio(audio_path, SAMPLE_RATE)
        audio, notes = align_audio(samples, capture.start + opts.audio_offset, frames, audio=audio_path, anim=capture.path)
        extra["audio_source"] = str(audio_path)
        extra.update(notes)
        audio_text = ", ".join([f"audio {audio_path.name}"] + [_AUDIO_NOTES[k].format(v) for k, v in notes.items()])
    parts = [f"{capture.path}: {capture.times.size} rows at {capture.fps:g} fps ({capture.duration:.2f} s)"
             f" -> clip {clip_id}: {frames} frames at {FPS} fps"]
    if capture.bad_rows:
        parts.append(f"{len(capture.bad_rows)} bad rows skipped")
    if gaps:
        parts.append(f"{sum(b - a + 1 for a, b in gaps)} frames interpolated across {len(gaps)} gap(s)")
    parts += list(capture.repairs)
    parts.append(audio_text)
    parts.append(f"emotion {emotion or 'none'}")
    return PreparedClip(clip_id, capture.path, blendshapes, rotations, audio, emotion, extra,
                        "; ".join(parts), len(capture.bad_rows))


def expand_inputs(inputs: Iterable[str | Path], suffix: str, select=None, echo=print) -> list[Path]:
    """Files as given, folders searched recursively for ``suffix`` (hidden entries ignored).
    ``select(files) -> (kept, [(file, reason), ...])`` lets a format leave files out, reported."""
    out: list[Path] = []
    for raw in inputs:
        p = Path(raw)
        if p.is_dir():
            found = sorted(q for q in p.rglob("*") if q.is_file() and q.suffix.lower() == suffix
                           and not any(part.startswith(".") for part in q.relative_to(p).parts))
            if select is not None:
                found, left_out = select(found)
                for q, why in left_out:
                    echo(f"{q}: not imported ({why}; name the file itself to import it)")
            if not found:
                raise CaptureImportError(f"{p}: no *{suffix} files found in this folder")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise CaptureImportError(f"{p}: no such file or folder")
    seen: set[Path] = set()
    unique = []
    for p in out:
        if p.resolve() not in seen:
            seen.add(p.resolve())
            unique.append(p)
    return unique


@dataclass
class ImportReport:
    out: Path
    records: list[ClipRecord] = field(default_factory=list)
    frames: int = 0
    skipped_rows: int = 0
    written: bool = False


def run_import(
    fmt: str, inputs: Sequence[str | Path], out: str | Path, opts: ImportOptions, *,
    read: Reader, suffix: str, select=None, force: bool = False, dry_run: bool = False, echo=print,
) -> ImportReport:
    """Check every input (read, resample, pair and align audio), then write the corpus ``out``."""
    out = Path(out)
    if (out / METADATA).exists() and not force and not dry_run:
        raise OutputExistsError(f"{out}: already holds a corpus (pass --force to replace it)")
    files = expand_inputs(inputs, suffix, select, echo)
    if opts.audio is not None and len(files) != 1:
        raise CaptureImportError(f"--audio names one file but {len(files)} captures were given; "
                                 "pair them by name instead (<stem>.wav beside each)")
    ids: list[str] = []
    for path in files:  # unique ids in input order: a repeated stem gets -2, -3, ...
        base = safe_clip_id(path.stem)
        clip_id, n = base, 1
        while clip_id in ids:
            n += 1
            clip_id = f"{base}-{n}"
        ids.append(clip_id)

    errors: list[str] = []
    kept: dict[str, PreparedClip] = {}
    kept_samples = 0
    for path, clip_id in zip(files, ids):
        try:
            clip = prepare_clip(read(path, opts), opts, clip_id, suffix)
        except INPUT_ERRORS as exc:
            errors.append(str(exc))
            continue
        if kept_samples + clip.audio.size <= _KEEP_SAMPLES:
            kept[clip_id] = clip
            kept_samples += clip.audio.size
    if errors:
        listed = "\n  ".join(errors[:10]) + (f"\n  ... and {len(errors) - 10} more" if len(errors) > 10 else "")
        raise CaptureImportError(f"{len(errors)} of {len(files)} file(s) cannot be imported; nothing was written:\n  {listed}")

    report = ImportReport(out)
    writer = None if dry_run else CorpusWriter(out, name=out.name, overwrite=force, importer=fmt)
    for path, clip_id in zip(files, ids):
        clip = kept.pop(clip_id, None) or prepare_clip(read(path, opts), opts, clip_id, suffix)
        if writer is not None:
            rec = writer.add(clip_id, clip.audio, clip.blendshapes, split=opts.split, rotations=clip.rotations,
                             emotion=clip.emotion, speaker=opts.speaker, language=opts.language,
                             source=str(path), extra=clip.extra)
            report.records.append(rec)
        report.frames += clip.frames
        report.skipped_rows += clip.skipped_rows
        echo(clip.summary)
    if writer is not None:
        writer.close()
        report.written = True
    where = f"-> {out}" if writer is not None else "(dry run: nothing written)"
    echo(f"{len(files)} clip(s), {report.frames} frames ({report.frames / FPS:.1f} s), "
         f"{report.skipped_rows} bad row(s) skipped {where}")
    return report
