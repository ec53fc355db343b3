"""The real-speech lip-sync benchmark: phone classes per animation frame, AUCs of mouth channels.

Real read speech with its transcript is force aligned to phones (emodiffusion.phone_alignment);
each 25 fps frame takes the phone at its centre; a contrast asks whether a mouth channel is
larger on frames of one phone class than of another (the Mann-Whitney AUC), pooled over every
frame of every clip, at lag 0 and at the best lag in -3..3 frames. Defined in docs/metrics.md.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from scipy.stats import rankdata

from emodiffusion.audio.loading import SAMPLE_RATE, load_audio
from emodiffusion.blendshapes import channel_index
from emodiffusion.phone_alignment import SILENCE_PHONE, Alignment, AlignmentCache
from emodiffusion.audio.features import speech_envelope
from emodiffusion.timing import FPS as MODEL_FPS, samples_per_frame

OPEN_VOWELS = ("AA", "AE", "AH", "AO", "AW", "AY")
BILABIALS = ("P", "B", "M")
ROUNDED = ("UW", "OW", "W", "UH", "OY")
SPREAD = ("IY", "IH", "EY", "EH")


@dataclass(frozen=True)
class Contrast:
    name: str
    title: str
    channels: tuple[str, ...]  # summed
    first: tuple[str, ...]     # the class expected to have the larger value
    second: tuple[str, ...]


CONTRASTS = (
    Contrast("open_vs_closure", "jawOpen: open vowels vs closures + silence", ("jawOpen",), OPEN_VOWELS,
             BILABIALS + (SILENCE_PHONE,)),
    Contrast("open_vs_bilabial", "jawOpen: open vowels vs bilabials (P B M)", ("jawOpen",), OPEN_VOWELS, BILABIALS),
    Contrast("rounded_vs_spread", "mouthFunnel + mouthPucker: rounded vs spread vowels",
             ("mouthFunnel", "mouthPucker"), ROUNDED, SPREAD),
)
LAGS = tuple(range(-3, 4))  # lag L pairs the channel at frame t + L with the phone at frame t (L > 0: mouth late)
JAW_OPEN = channel_index("jawOpen")
# Words of the LJ Speech transcripts missing from pocketsphinx's dictionary (ARPAbet, as read there)
EXTRA_PRONUNCIATIONS = {
    "woodcutters": "W UH D K AH T ER Z", "shapeliness": "SH EY P L IY N AH S", "missals": "M IH S AH L Z",
    "maintz": "M AY N T S", "schoeffer": "SH EH F ER", "pleasanter": "P L EH Z AH N T ER",
    "sweynheim": "S W EY N HH AY M", "pannartz": "P AE N AA R T S", "subiaco": "S UW B IY AA K OW",
}


# ------------------------------------------------------------------------------------------
# Frames and classes
# ------------------------------------------------------------------------------------------

def phone_frames(phones: Sequence, frames: int, fps: float = MODEL_FPS) -> np.ndarray:
    """The phone at the time k / fps of each frame k (where the corpus and the loudness envelope put
    frame k); '' where no segment covers it."""
    out = np.full(frames, "", dtype=object)
    if not phones:
        return out
    starts = np.array([p.start for p in phones])
    ends = np.array([p.end for p in phones])
    if np.any(np.diff(starts) < 0):
        raise ValueError("phone segments must be in time order")
    centres = np.arange(frames) / fps
    idx = np.searchsorted(starts, centres, side="right") - 1
    for k, i in enumerate(idx):
        if i >= 0 and centres[k] < ends[i]:
            out[k] = phones[i].label
    return out


def class_masks(labels: np.ndarray, contrast: Contrast) -> tuple[np.ndarray, np.ndarray]:
    labels = np.asarray(labels, dtype=object)
    return np.isin(labels, contrast.first), np.isin(labels, contrast.second)


def auc(first: np.ndarray, second: np.ndarray) -> float:
    """P(a value of ``first`` > a value of ``second``), ties counted half (Mann-Whitney U / n1 n2)."""
    a, b = np.asarray(first, np.float64).ravel(), np.asarray(second, np.float64).ravel()
    if a.size == 0 or b.size == 0:
        return float("nan")
    ranks = rankdata(np.concatenate([a, b]))  # average ranks: a tie adds half to U
    u = ranks[: a.size].sum() - a.size * (a.size + 1) / 2.0
    return float(u / (a.size * b.size))


def lagged_auc(values: Sequence[np.ndarray], labels: Sequence[np.ndarray], contrast: Contrast,
               lags: Sequence[int] = LAGS) -> dict[int, float]:
    """AUC per lag, pooled over all frames of all clips (``values[i]`` and ``labels[i]`` per clip)."""
    out = {}
    for lag in lags:
        firsts, seconds = [], []
        for v, lab in zip(values, labels):
            v = np.asarray(v, np.float64)
            if v.shape[0] != len(lab):
                raise ValueError(f"a clip has {v.shape[0]} values but {len(lab)} frame labels")
            t = np.arange(len(lab))
            ok = (t + lag >= 0) & (t + lag < len(lab))
            m1, m2 = class_masks(lab, contrast)
            firsts.append(v[t[ok & m1] + lag])
            seconds.append(v[t[ok & m2] + lag])
        out[int(lag)] = auc(np.concatenate(firsts), np.concatenate(seconds))
    return out


def best_lag(by_lag: dict[int, float]) -> int:
    """The lag of the largest AUC (on a tie the smaller |lag|, then the earlier one)."""
    finite = {k: v for k, v in by_lag.items() if np.isfinite(v)}
    if not finite:
        return 0
    return max(finite, key=lambda k: (finite[k], -abs(k), -k))


def contrast_values(seq: np.ndarray, contrast: Contrast) -> np.ndarray:
    seq = np.asarray(seq, np.float64)
    return sum(seq[:, channel_index(c)] for c in contrast.channels)


def frame_loudness(audio: np.ndarray, frames: int) -> np.ndarray:
    """RMS loudness of the 80 ms centred on each frame's time k / fps (audio.features.speech_envelope)."""
    return speech_envelope(audio, samples_per_frame(SAMPLE_RATE, MODEL_FPS), frames=frames)


# ------------------------------------------------------------------------------------------
# Listening conditions (seeded, so every model hears the same degraded audio)
# ------------------------------------------------------------------------------------------

REVERB_RT60_S = 0.5
REVERB_DRR_DB = 0.0


def add_white_noise(audio: np.ndarray, snr_db: float, seed: int) -> np.ndarray:
    """Gaussian white noise at ``snr_db`` below the clip's mean power."""
    a = np.asarray(audio, np.float64)
    power = np.mean(a * a)
    noise = np.random.default_rng(seed).standard_normal(a.size) * np.sqrt(power / 10 ** (snr_db / 10))
    return (a + noise).astype(np.float32)


def room_impulse_response(rt60: float = REVERB_RT60_S, drr_db: float = REVERB_DRR_DB, seed: int = 0,
                          sample_rate: int = SAMPLE_RATE) -> np.ndarray:
    """A direct tap of 1 and a Gaussian noise tail decaying 60 dB in ``rt60`` s (energy ``drr_db`` below it)."""
    n = int(round(rt60 * sample_rate))
    t = np.arange(1, n) / sample_rate
    tail = np.random.default_rng(seed).standard_normal(n - 1) * np.exp(-3 * np.log(10) * t / rt60)
    tail *= np.sqrt(10 ** (-drr_db / 10) / np.sum(tail * tail))
    return np.concatenate([[1.0], tail])


def reverberate(audio: np.ndarray, seed: int, rt60: float = REVERB_RT60_S, drr_db: float = REVERB_DRR_DB) -> np.ndarray:
    """The clip through ``room_impulse_response`` (cut to the clip's length), at the clip's RMS."""
    from scipy.signal import fftconvolve

    a = np.asarray(audio, np.float64)
    wet = fftconvolve(a, room_impulse_response(rt60, drr_db, seed))[: a.size]
    scale = np.sqrt(np.mean(a * a) / max(np.mean(wet * wet), 1e-20))
    return (wet * scale).astype(np.float32)


CONDITIONS: dict[str, Callable[[np.ndarray, int], np.ndarray]] = {
    "clean": lambda a, seed: np.asarray(a, np.float32),
    "snr20": lambda a, seed: add_white_noise(a, 20.0, seed),
    "snr10": lambda a, seed: add_white_noise(a, 10.0, seed),
    "reverb": lambda a, seed: reverberate(a, seed),
}
CONDITION_TITLES = {"clean": "clean", "snr20": "white noise, 20 dB SNR", "snr10": "white noise, 10 dB SNR",
                    "reverb": f"reverberation, RT60 {REVERB_RT60_S} s, DRR {REVERB_DRR_DB:g} dB"}


# ------------------------------------------------------------------------------------------
# Data and the benchmark
# ------------------------------------------------------------------------------------------

@dataclass
class RealClip:
    name: str
    path: Path
    transcript: str
    audio: np.ndarray | None = None
    alignment: Alignment | None = None

    @property
    def frames(self) -> int:
        return max(1, int(round(len(self.audio) / (SAMPLE_RATE / MODEL_FPS))))  # as the pipeline counts them


def real_speech_clips(data: str | Path) -> list[RealClip]:
    """LJ Speech clips (``ljspeech/metadata.csv``: id|text|normalised text) and ``misc/jfk.flac``."""
    data = Path(data)
    if not data.is_dir():
        raise FileNotFoundError(f"{data}: no such folder (expected ljspeech/ and misc/jfk.flac under it)")
    clips = []
    meta = data / "ljspeech" / "metadata.csv"
    if meta.exists():
        with meta.open(newline="", encoding="utf-8") as fh:
            for n, row in enumerate(csv.reader(fh, delimiter="|", quoting=csv.QUOTE_NONE), 1):
                if len(row) != 3:
                    raise ValueError(f"{meta}: line {n}: expected id|text|normalised text, got {len(row)} fields")
                wav = data / "ljspeech" / f"{row[0]}.wav"
                if not wav.exists():
                    raise FileNotFoundError(f"{meta}: line {n}: {wav} is missing")
                clips.append(RealClip(row[0], wav, row[2]))
    jfk = data / "misc" / "jfk.flac"
    if jfk.exists():
        txt = jfk.with_suffix(".txt")
        if not txt.exists():
            raise FileNotFoundError(f"{jfk}: its transcript {txt} is missing")
        clips.append(RealClip("jfk", jfk, txt.read_text(encoding="utf-8").strip()))
    if not clips:
        raise FileNotFoundError(f"{data}: neither ljspeech/metadata.csv nor misc/jfk.flac found")
    return clips


def aligned_clips(data: str | Path, cache_dir: str | Path) -> list[RealClip]:
    """The benchmark's clips under ``data``, loaded and aligned through the cache in ``cache_dir``."""
    return prepare(real_speech_clips(data), AlignmentCache(cache_dir, EXTRA_PRONUNCIATIONS))


def prepare(clips: list[RealClip], cache: AlignmentCache) -> list[RealClip]:
    """Load each clip at 16 kHz and align it (through the cache)."""
    for c in clips:
        if c.audio is None:
            c.audio = load_audio(c.path, SAMPLE_RATE)
        if c.alignment is None:
            c.alignment = cache.get(c.name, c.audio, c.transcript)
    return clips


class LoudnessEnvelope:
    """No model: every channel is the frame's RMS loudness (the reference row)."""

    name = "RMS loudness envelope"

    def predict(self, audio, frames, *, record=None, seed=0):
        return np.repeat(frame_loudness(audio, frames)[:, None], 51, axis=1)


def score(seqs: Sequence[np.ndarray], clips: Sequence[RealClip]) -> dict:
    """The contrasts (lag 0, best lag, every lag) and the jawOpen-loudness correlation, pooled."""
    labels = [phone_frames(c.alignment.phones, c.frames) for c in clips]
    out = {"frames": int(sum(len(x) for x in labels))}
    for con in CONTRASTS:
        by_lag = lagged_auc([contrast_values(s, con) for s in seqs], labels, con)
        lag = best_lag(by_lag)
        first, second = (int(sum(class_masks(lab, con)[i].sum() for lab in labels)) for i in (0, 1))
        out[con.name] = {"lag0": by_lag[0], "best_lag": lag, "best": by_lag[lag],
                         "by_lag": {str(k): v for k, v in by_lag.items()}, "frames_first": first, "frames_second": second}
    jaw = np.concatenate([np.asarray(s, np.float64)[:, JAW_OPEN] for s in seqs])
    loud = np.concatenate([frame_loudness(c.audio, c.frames) for c in clips])
    out["jaw_loudness_corr"] = float(np.corrcoef(jaw, loud)[0, 1]) if jaw.std() > 0 and loud.std() > 0 else float("nan")
    return out


def run_benchmark(predictor, clips: Sequence[RealClip], *, seed: int = 0,
                  conditions: Sequence[str] = tuple(CONDITIONS)) -> dict:
    """``predictor.predict(audio, frames, seed=...)`` on every clip under every condition.

    Labels come from the clean audio's alignment; the jawOpen-loudness correlation uses the clean
    loudness, so it shows what noise does to the mouth. Condition noise is seeded by clip order.
    """
    result = {}
    for cond in conditions:
        if cond not in CONDITIONS:
            raise ValueError(f"unknown condition {cond!r}; known: {', '.join(CONDITIONS)}")
        seqs = []
        for i, c in enumerate(clips):
            audio = CONDITIONS[cond](c.audio, 1000 + i)
            y = np.asarray(predictor.predict(audio, c.frames, seed=seed), np.float64)
            if y.shape != (c.frames, 51):
                raise ValueError(f"{getattr(predictor, 'name', predictor)}: {c.name}: got shape {y.shape}, "
                                 f"expected ({c.frames}, 51)")
            seqs.append(y)
        result[cond] = score(seqs, clips)
    return result


def format_markdown(rows: Sequence[tuple[str, dict]]) -> str:
    """Two tables: clean speech (lag 0 and best lag), and lag-0 AUCs under each condition."""
    def cell(r):
        return f"{r['lag0']:.3f} ({r['best']:.3f} @ {r['best_lag']:+d})"

    head = "| model | " + " | ".join(c.title for c in CONTRASTS) + " | jawOpen-loudness r |"
    lines = [head, "|---" * (len(CONTRASTS) + 2) + "|"]
    for label, res in rows:
        r = res["clean"]
        lines.append(f"| {label} | " + " | ".join(cell(r[c.name]) for c in CONTRASTS) + f" | {r['jaw_loudness_corr']:.3f} |")
    conds = [c for c in CONDITIONS if c != "clean" and all(c in res for _, res in rows)]
    if conds:
        lines += ["", "Lag 0 AUC, open vs closure+silence / open vs bilabial / rounded vs spread (best lag of each), "
                  "and the jawOpen-loudness r, under each condition:", "",
                  "| model | " + " | ".join(CONDITION_TITLES[c] for c in conds) + " |", "|---" * (len(conds) + 1) + "|"]
        for label, res in rows:
            cells = []
            for c in conds:
                r = res[c]
                aucs = " / ".join(f"{r[x.name]['lag0']:.3f}" for x in CONTRASTS)
                lags = ", ".join(f"{r[x.name]['best_lag']:+d}" for x in CONTRASTS)
                cells.append(f"{aucs} ({lags}); r {r['jaw_loudness_corr']:.2f}")
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
