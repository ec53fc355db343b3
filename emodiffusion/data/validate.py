"""Check every record of a corpus, and summarise a corpus (``corpus validate`` / ``corpus info``)."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from emodiffusion import fileio
from emodiffusion.blendshapes import MODEL_51, NUM_CHANNELS, VALUE_RANGE, VALUE_TOLERANCE, canonical
from emodiffusion.data.corpus import MANIFEST, METADATA, ClipRecord, CorpusError, read_metadata
from emodiffusion.emotions import normalize_emotion
from emodiffusion.timing import SAMPLE_RATE


@dataclass
class Problem:
    file: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}: {self.message}"


@dataclass
class ValidationReport:
    root: Path
    clips_checked: int = 0
    problems: list[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def add(self, file, message: str) -> None:
        self.problems.append(Problem(str(file), message))


def _audio_info(path: Path) -> tuple[int, int, int]:
    """(frames, sample rate, channels) without decoding the samples."""
    import soundfile as sf

    info = sf.info(str(path))
    return info.frames, info.samplerate, info.channels


def validate_corpus(root: str | Path, *, check_audio_samples: bool = True) -> ValidationReport:
    """Every problem of every record, each with its file: a corpus is valid when the list is empty.

    Checks: metadata and manifest parse; fields and types; files exist; blendshapes are
    float32 T x 51, finite, within the ARKit range (with the documented tolerance), and have the
    record's frame count; audio is readable, 16 kHz mono, finite, and its length agrees with the
    animation within one frame; rotations (when present) are T x 9 and finite.
    """
    root = Path(root)
    report = ValidationReport(root)
    try:
        meta = read_metadata(root)
    except CorpusError as exc:
        report.add(root / METADATA, str(exc))
        return report
    channels = meta.get("channels")
    if channels is not None:
        try:
            if [canonical(c) for c in channels] != list(MODEL_51):
                report.add(root / METADATA, "field 'channels' is not the model51 order")
        except ValueError as exc:
            report.add(root / METADATA, f"field 'channels': {exc}")
    sr_expected = int(meta.get("sample_rate", SAMPLE_RATE))
    manifest = root / MANIFEST
    if not manifest.exists():
        report.add(manifest, "missing")
        return report
    seen: dict[str, int] = {}
    lo, hi = VALUE_RANGE[0] - VALUE_TOLERANCE, VALUE_RANGE[1] + VALUE_TOLERANCE
    for lineno, line in enumerate(manifest.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        where = f"{manifest}:{lineno}"
        try:
            rec = ClipRecord.from_json(json.loads(line), where=where)
        except (json.JSONDecodeError, CorpusError, TypeError) as exc:
            report.add(where, str(exc))
            continue
        report.clips_checked += 1
        if rec.id in seen:
            report.add(where, f"clip id {rec.id!r} already used on line {seen[rec.id]}")
        seen[rec.id] = lineno
        _check_record(root, rec, where, report, sr_expected, lo, hi, check_audio_samples)
    return report


def _check_record(root, rec: ClipRecord, where, report, sr_expected, lo, hi, check_audio_samples) -> None:
    if rec.intensity is not None and not (0.0 <= rec.intensity <= 1.0):
        report.add(where, f"field 'intensity' is {rec.intensity}; expected 0..1")
    if rec.frames <= 0:
        report.add(where, f"field 'frames' is {rec.frames}; expected > 0")
    for seg in rec.emotion_segments or []:
        try:
            s, e, emo, inten = seg
            normalize_emotion(emo)
            if not (0 <= s < e <= rec.frames):
                raise ValueError(f"frames {s}..{e} outside 0..{rec.frames}")
        except (ValueError, TypeError) as exc:
            report.add(where, f"field 'emotion_segments' entry {seg!r}: {exc}")
    bs_path = root / rec.blendshapes
    if not bs_path.exists():
        report.add(bs_path, f"missing (clip {rec.id})")
    else:
        try:
            bs = fileio.read_npy(bs_path)
        except Exception as exc:  # a corrupt file: say which and why
            report.add(bs_path, f"unreadable ({exc})")
            bs = None
        if bs is not None:
            if bs.ndim != 2 or bs.shape[1] != NUM_CHANNELS:
                report.add(bs_path, f"shape {bs.shape}; expected (frames, {NUM_CHANNELS})")
            elif bs.shape[0] != rec.frames:
                report.add(bs_path, f"{bs.shape[0]} frames but the record says {rec.frames}")
            if bs.dtype != np.float32:
                report.add(bs_path, f"dtype {bs.dtype}; expected float32")
            if not np.all(np.isfinite(bs)):
                report.add(bs_path, f"{int(np.count_nonzero(~np.isfinite(bs)))} NaN or infinite values")
            elif bs.size and (bs.min() < lo or bs.max() > hi):
                bad = np.argwhere((bs < lo) | (bs > hi))[0]
                report.add(bs_path, f"values outside [{lo:.2f}, {hi:.2f}]: min {bs.min():.3f}, max {bs.max():.3f} "
                                    f"(first at frame {bad[0]}, channel {MODEL_51[bad[1]]})")
    audio_path = root / rec.audio
    if not audio_path.exists():
        report.add(audio_path, f"missing (clip {rec.id})")
    else:
        try:
            n, sr, ch = _audio_info(audio_path)
        except Exception as exc:
            report.add(audio_path, f"unreadable audio ({exc})")
        else:
            if sr != sr_expected:
                report.add(audio_path, f"sample rate {sr}; expected {sr_expected}")
            if ch != 1:
                report.add(audio_path, f"{ch} channels; expected mono")
            audio_frames = n / sr * rec.fps
            if abs(audio_frames - rec.frames) > 1.0:
                report.add(audio_path, f"audio covers {audio_frames:.1f} frames but the animation has {rec.frames} "
                                       "(they must agree within one frame)")
            if abs(n / sr - rec.duration) > 1.0 / rec.fps:
                report.add(where, f"field 'duration' is {rec.duration:.3f} s but the audio lasts {n / sr:.3f} s")
            if check_audio_samples:
                import soundfile as sf

                samples, _ = sf.read(str(audio_path), dtype="float32")
                if not np.all(np.isfinite(samples)):
                    report.add(audio_path, "NaN or infinite samples")
    if rec.rotations is not None:
        rot_path = root / rec.rotations
        if not rot_path.exists():
            report.add(rot_path, f"missing (clip {rec.id})")
        else:
            rot = fileio.read_npy(rot_path)
            if rot.shape != (rec.frames, 9):
                report.add(rot_path, f"shape {rot.shape}; expected ({rec.frames}, 9)")
            elif not np.all(np.isfinite(rot)):
                report.add(rot_path, "NaN or infinite values")


def corpus_summary(root: str | Path) -> dict:
    """Counts per split, emotion, speaker and language; durations; value ranges per channel."""
    from emodiffusion.data.corpus import Corpus

    corpus = Corpus(root)
    recs = corpus.records
    durations = np.array([r.duration for r in recs], dtype=np.float64)
    mins = np.full(NUM_CHANNELS, np.inf)
    maxs = np.full(NUM_CHANNELS, -np.inf)
    sums = np.zeros(NUM_CHANNELS)
    count = 0
    for r in recs:
        bs = corpus.load_blendshapes(r)
        if bs.size:
            mins = np.minimum(mins, bs.min(0))
            maxs = np.maximum(maxs, bs.max(0))
            sums += bs.sum(0)
            count += bs.shape[0]

    def counts(key) -> dict:
        # a field nobody filled in is "unlabelled", not the Python word None
        return dict(sorted(Counter("unlabelled" if key(r) is None else str(key(r)) for r in recs).items()))

    return {
        "root": str(corpus.root),
        "name": corpus.meta.get("name", ""),
        "clips": len(recs),
        "frames": int(sum(r.frames for r in recs)),
        "hours": float(durations.sum() / 3600.0),
        "duration_s": {
            "total": float(durations.sum()),
            "min": float(durations.min()) if len(recs) else 0.0,
            "mean": float(durations.mean()) if len(recs) else 0.0,
            "max": float(durations.max()) if len(recs) else 0.0,
        },
        "splits": counts(lambda r: r.split),
        "emotions": counts(lambda r: r.emotion),
        "intensities": counts(lambda r: r.intensity),
        "speakers": counts(lambda r: r.speaker),
        "languages": counts(lambda r: r.language),
        # the speech engine of synthetic clips (extra.engine, docs/corpus-format.md); {} for other corpora
        "engines": counts(lambda r: r.extra.get("engine")) if any("engine" in r.extra for r in recs) else {},
        "emotion_changes": sum(1 for r in recs if r.emotion_segments and len(r.emotion_segments) > 1),
        "channels": {
            name: {"min": float(mins[i]), "mean": float(sums[i] / max(count, 1)), "max": float(maxs[i])}
            for i, name in enumerate(MODEL_51)
        } if count else {},
    }


def format_summary(s: dict) -> str:
    """The human-readable text ``corpus info`` prints."""
    lines = [
        f"corpus {s['root']}" + (f" ({s['name']})" if s["name"] else ""),
        f"  clips {s['clips']}, frames {s['frames']}, {s['duration_s']['total'] / 60:.1f} min of audio "
        f"(clip length min {s['duration_s']['min']:.2f} s, mean {s['duration_s']['mean']:.2f} s, "
        f"max {s['duration_s']['max']:.2f} s)",
    ]
    for key in ("splits", "emotions", "intensities", "speakers", "languages"):
        lines.append(f"  {key:<11} " + ", ".join(f"{k}: {v}" for k, v in s[key].items()))
    if s.get("engines"):
        lines.append("  engines     " + ", ".join(f"{k}: {v}" for k, v in s["engines"].items()))
    lines.append(f"  clips whose emotion changes: {s['emotion_changes']}")
    if s["channels"]:
        ch = s["channels"]
        active = sorted(ch, key=lambda n: -ch[n]["max"])
        lines.append("  value range over all channels: "
                     f"min {min(c['min'] for c in ch.values()):.3f}, max {max(c['max'] for c in ch.values()):.3f}")
        lines.append("  most active channels (max / mean): " + ", ".join(
            f"{n} {ch[n]['max']:.2f}/{ch[n]['mean']:.2f}" for n in active[:8]))
        never = [n for n in ch if ch[n]["max"] <= 1e-6]
        if never:
            lines.append(f"  channels never active: {', '.join(never)}")
    return "\n".join(lines)
