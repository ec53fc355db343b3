"""The paper's metrics (FBE, EBE, FDD) and the project's extra measures, on numpy arrays.

Every function takes sequences as float arrays [frames, 51] in model51 order (one per clip) and
computes per sequence first, then averages over sequences, so long clips do not outweigh short
ones. Formulas are written out in docs/metrics.md; tests check them on hand-computed arrays.
"""

from __future__ import annotations

from typing import Sequence

import math

import numpy as np

from emodiffusion.blendshapes import BROW_NAMES, DEFAULT_REGIONS, MODEL_51, FaceRegions, channel_index
from emodiffusion.audio.features import speech_envelope  # the pipeline's silence envelope, scored here too
from emodiffusion.timing import FPS, SAMPLE_RATE, samples_per_frame

Array = np.ndarray
BROWS = [channel_index(n) for n in BROW_NAMES]
JAW_OPEN = channel_index("jawOpen")


def _pairs(preds: Sequence[Array], gts: Sequence[Array]):
    if len(preds) != len(gts):
        raise ValueError(f"{len(preds)} predictions for {len(gts)} ground-truth sequences")
    for i, (p, g) in enumerate(zip(preds, gts)):
        p, g = np.asarray(p, np.float64), np.asarray(g, np.float64)
        if p.shape != g.shape:
            raise ValueError(f"sequence {i}: prediction {p.shape} and ground truth {g.shape} differ")
        if p.ndim != 2 or p.shape[1] != len(MODEL_51):
            raise ValueError(f"sequence {i}: expected frames x {len(MODEL_51)}, got {p.shape}")
        if p.shape[0] == 0:
            raise ValueError(f"sequence {i}: no frames")
        yield p, g


def fbe(preds, gts, channels: Sequence[int] | None = None) -> float:
    """Facial Blendshape Error: mean over sequences of the mean over frames of ||e_t||_2.

    ``channels`` restricts the norm (the mouth variant passes the mouth region).
    """
    idx = slice(None) if channels is None else list(channels)
    return float(np.mean([np.linalg.norm((p - g)[:, idx], axis=1).mean() for p, g in _pairs(preds, gts)]))


def ebe(preds, gts, channels: Sequence[int] = BROWS) -> float:
    """Emotional Blendshape Error: mean over sequences of the mean over frames of max_k |e_tk|.

    Default: the five brow channels (the paper's emphasis on the eyebrows); pass the upper-face
    region for the whole-upper-face variant.
    """
    idx = list(channels)
    return float(np.mean([np.abs(p - g)[:, idx].max(axis=1).mean() for p, g in _pairs(preds, gts)]))


def fdd_per_sequence(preds, gts, channels: Sequence[int] = DEFAULT_REGIONS.upper) -> Array:
    """Upper-face dynamics deviation per sequence (CodeTalker's FDD on blendshapes).

    The template is the neutral face (all zeros), so the per-channel displacement is b^2;
    s_k = std over time of b[t, k]^2; FDD_seq = mean_k s_k(GT) - mean_k s_k(pred).
    Positive: the prediction moves less than the ground truth.
    """
    idx = list(channels)
    return np.array([(g[:, idx] ** 2).std(axis=0).mean() - (p[:, idx] ** 2).std(axis=0).mean()
                     for p, g in _pairs(preds, gts)])


def fdd(preds, gts, channels: Sequence[int] = DEFAULT_REGIONS.upper) -> dict:
    d = fdd_per_sequence(preds, gts, channels)
    return {"abs": float(np.abs(d).mean()), "signed": float(d.mean())}


def jitter(seqs: Sequence[Array], fps: float = FPS) -> float:
    """Mean absolute acceleration (per second squared), averaged over channels, frames, sequences."""
    vals = []
    for s in seqs:
        s = np.asarray(s, np.float64)
        if s.shape[0] < 3:
            continue
        vals.append(np.abs(np.diff(s, n=2, axis=0)).mean() * fps * fps)
    if not vals:
        raise ValueError("jitter needs sequences of at least 3 frames")
    return float(np.mean(vals))


# ------------------------------------------------------------------------------------------
# Lip sync without ground truth
# ------------------------------------------------------------------------------------------

def silent_frames(envelope: Array, threshold_db: float = -35.0) -> Array:
    """Frames quieter than ``threshold_db`` below the clip's loudest frame."""
    env = np.asarray(envelope, np.float64)
    peak = env.max(initial=0.0)
    if peak <= 0:
        return np.ones_like(env, dtype=bool)
    return 20 * np.log10(np.maximum(env, 1e-12) / peak) < threshold_db


def lag_correlation(a: Array, b: Array, lag: int) -> float:
    """Pearson correlation of a[t] with b[t + lag]."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if lag > 0:
        a, b = a[:-lag], b[lag:]
    elif lag < 0:
        a, b = a[-lag:], b[:lag]
    if len(a) < 3 or a.std() == 0 or b.std() == 0:
        return 0.0
    return float(np.corrcoef(a, b)[0, 1])


def lip_sync(seq: Array, audio: Array, sample_rate: int = SAMPLE_RATE, fps: float = FPS,
             max_lag: int = 10, closed_below: float = 0.1) -> dict:
    """Lip-sync measures of one generated sequence against its speech, with no ground truth.

    - ``env_corr``: correlation of jawOpen with the speech envelope at lag 0;
    - ``best_lag``: the lag in frames (-max_lag..max_lag) where that correlation peaks
      (positive: the mouth lags the audio);
    - ``silence_jaw``: mean jawOpen over silent frames; ``silence_closed``: the fraction of silent
      frames with jawOpen below ``closed_below``.
    """
    seq = np.asarray(seq, np.float64)
    env = speech_envelope(audio, samples_per_frame(sample_rate, fps), frames=seq.shape[0])
    jaw = seq[:, JAW_OPEN]
    corrs = {lag: lag_correlation(env, jaw, lag) for lag in range(-max_lag, max_lag + 1)}
    silent = silent_frames(env)
    return {
        "env_corr": corrs[0],
        "best_lag": int(max(corrs, key=corrs.get)),
        "silence_jaw": float(jaw[silent].mean()) if silent.any() else float("nan"),
        "silence_closed": float((jaw[silent] < closed_below).mean()) if silent.any() else float("nan"),
    }


# ------------------------------------------------------------------------------------------
# Diversity and multimodality (MDM's definitions) on motion features
# ------------------------------------------------------------------------------------------

def motion_features(seq: Array, regions: FaceRegions = DEFAULT_REGIONS) -> Array:
    """A fixed-length description of a sequence: per-channel mean and std over time."""
    seq = np.asarray(seq, np.float64)
    return np.concatenate([seq.mean(0), seq.std(0)])


def diversity(features: Array, pairs: int = 300, seed: int = 0) -> float:
    """Mean L2 distance between random pairs of different generated samples."""
    f = np.asarray(features, np.float64)
    if len(f) < 2:
        raise ValueError("diversity needs at least two samples")
    rng = np.random.default_rng(seed)
    a = rng.integers(0, len(f), pairs)
    b = (a + rng.integers(1, len(f), pairs)) % len(f)  # never the same sample
    return float(np.linalg.norm(f[a] - f[b], axis=1).mean())


def multimodality(features_per_condition: Sequence[Array], pairs: int = 20, seed: int = 0) -> float:
    """Mean L2 distance between pairs of samples generated for the same condition (audio)."""
    rng = np.random.default_rng(seed)
    dists = []
    for f in features_per_condition:
        f = np.asarray(f, np.float64)
        if len(f) < 2:
            raise ValueError("multimodality needs at least two samples per condition")
        a = rng.integers(0, len(f), pairs)
        b = (a + rng.integers(1, len(f), pairs)) % len(f)
        dists.append(np.linalg.norm(f[a] - f[b], axis=1).mean())
    return float(np.mean(dists))


# ------------------------------------------------------------------------------------------
# Seeds
# ------------------------------------------------------------------------------------------

def mean_interval(values: Sequence[float], confidence: float = 0.95) -> dict:
    """Mean and the half-width of its Student-t confidence interval over runs (e.g. seeds)."""
    v = np.asarray(values, np.float64)
    if v.size == 0:
        raise ValueError("no values")
    if v.size == 1:
        return {"mean": float(v[0]), "ci95": float("nan"), "n": 1}
    from scipy.stats import t

    half = t.ppf(0.5 + confidence / 2, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size)
    return {"mean": float(v.mean()), "ci95": float(half), "n": int(v.size)}


def proportion_interval(hits: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a proportion hits / n: always inside 0..1, sensible at 0 and n
    (a mean +- t half-width over few seeds is not: it gave 0.250 +- 3.177)."""
    if n <= 0:
        return float("nan"), float("nan")
    from scipy.stats import norm

    z = norm.ppf(0.5 + confidence / 2)
    p = hits / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def evaluate_sequences(preds, gts, regions: FaceRegions = DEFAULT_REGIONS, fps: float = FPS) -> dict:
    """The main table's metrics for one set of predictions (one seed)."""
    preds, gts = list(preds), list(gts)
    f = fdd(preds, gts, regions.upper)
    return {
        "FBE": fbe(preds, gts),
        "FBE_mouth": fbe(preds, gts, regions.mouth),
        "EBE": ebe(preds, gts, BROWS),
        "EBE_upper": ebe(preds, gts, regions.upper),
        "FDD": f["abs"],
        "FDD_signed": f["signed"],
        "jitter": jitter(preds, fps),
        "jitter_gt": jitter(gts, fps),
    }
