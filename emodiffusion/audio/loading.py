"""Read any speech file into 16 kHz mono float32, with clear errors for bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from emodiffusion.timing import SAMPLE_RATE  # audio is read at this rate by default



class AudioError(ValueError):
    pass


_VIDEO_SUFFIXES = {".mov", ".mp4", ".m4a", ".mkv", ".webm", ".aac", ".mp3", ".ogg", ".opus"}


def _read_soundfile(path: Path) -> tuple[np.ndarray, int]:
    import soundfile as sf

    data, sr = sf.read(str(path), dtype="float32", always_2d=True)
    return data, int(sr)


def _read_av(path: Path) -> tuple[np.ndarray, int]:
    """The audio track of a video or compressed file (Live Link Face .mov, mp3, ...)."""
    import av

    with av.open(str(path)) as container:
        streams = [s for s in container.streams if s.type == "audio"]
        if not streams:
            raise AudioError(f"{path}: has no audio track")
        stream = streams[0]
        sr = stream.rate or stream.codec_context.sample_rate
        chunks = []
        for frame in container.decode(stream):
            arr = frame.to_ndarray()
            if arr.dtype.kind == "i":
                arr = arr.astype(np.float32) / float(np.iinfo(arr.dtype).max)
            arr = arr.astype(np.float32)
            if frame.format.is_planar:
                arr = arr.T  # (samples, channels)
            else:
                arr = arr.reshape(-1, len(frame.layout.channels))
            chunks.append(arr)
    if not chunks:
        raise AudioError(f"{path}: the audio track is empty")
    return np.concatenate(chunks, axis=0), int(sr)


def read_audio_raw(path: str | Path) -> tuple[np.ndarray, int]:
    """(samples x channels float32, sample rate) as stored in the file."""
    path = Path(path)
    if not path.exists():
        raise AudioError(f"{path}: no such audio file")
    try:
        if path.suffix.lower() in _VIDEO_SUFFIXES:
            return _read_av(path)
        try:
            return _read_soundfile(path)
        except Exception:
            return _read_av(path)
    except AudioError:
        raise
    except Exception as exc:  # libsndfile / ffmpeg messages are cryptic: say which file
        raise AudioError(f"{path}: cannot read audio ({type(exc).__name__}: {exc})") from exc


def resample(samples: np.ndarray, sr_in: int, sr_out: int = SAMPLE_RATE) -> np.ndarray:
    if sr_in == sr_out:
        return np.asarray(samples, dtype=np.float32)
    import soxr

    return soxr.resample(np.asarray(samples, dtype=np.float32), sr_in, sr_out, quality="HQ").astype(np.float32)


def to_mono(samples: np.ndarray) -> np.ndarray:
    samples = np.asarray(samples, dtype=np.float32)
    return samples if samples.ndim == 1 else samples.mean(axis=1)


def check_samples(samples: np.ndarray, *, where: str, max_duration: float | None = None, sr: int = SAMPLE_RATE) -> None:
    if samples.size == 0:
        raise AudioError(f"{where}: audio has zero length")
    if not np.all(np.isfinite(samples)):
        bad = int(np.count_nonzero(~np.isfinite(samples)))
        raise AudioError(f"{where}: audio has {bad} NaN or infinite samples")
    if max_duration is not None and samples.shape[0] / sr > max_duration:
        raise AudioError(
            f"{where}: audio is {samples.shape[0] / sr:.1f} s long, over the limit of {max_duration:.1f} s "
            "(raise --max-duration to allow it)"
        )


def load_audio(
    path: str | Path, sample_rate: int = SAMPLE_RATE, *, max_duration: float | None = None
) -> np.ndarray:
    """Mono float32 samples at ``sample_rate`` from any file soundfile or PyAV reads."""
    data, sr = read_audio_raw(path)
    mono = to_mono(data)
    check_samples(mono, where=str(path), max_duration=max_duration, sr=sr)
    return resample(mono, sr, sample_rate)


def prepare_audio(source, sample_rate: int | None = None, *, target_rate: int = SAMPLE_RATE):
    """A path (any format ``load_audio`` reads) or an array or tensor [S] / [S, channels] at
    ``sample_rate`` -> a mono float32 torch tensor [S] at ``target_rate``."""
    import torch

    if isinstance(source, (str, Path)):
        return torch.from_numpy(load_audio(source, target_rate))
    if sample_rate is None:
        raise ValueError("prepare_audio: an array needs its sample_rate")
    arr = source.detach().cpu().numpy() if isinstance(source, torch.Tensor) else np.asarray(source)
    mono = to_mono(arr)
    check_samples(mono, where="audio array", sr=sample_rate)
    return torch.from_numpy(resample(mono, sample_rate, target_rate))
