"""Statistics of upper-face motion, computed the same way for real takes and synthetic clips.

All work on [frames, 51] model51 arrays on the 25 fps grid (real 60 fps takes are first
resampled with ``LiveLinkTake.to_grid(25)``), so real and synthetic figures are comparable.
"""

from __future__ import annotations

import numpy as np

from emodiffusion.blendshapes import BROW_NAMES, UPPER_FACE_NAMES, channel_index

BLINK_EXCURSION = 0.2     # lid closure over the running baseline that counts as a blink
BASELINE_S = 2.0          # running-median window of the lid baseline (lowered lids are not blinks)
SACCADE_SPEED = 2.0       # gaze speed (eyeLook units per second) that counts as a gaze shift

_BLINK = [channel_index("eyeBlinkLeft"), channel_index("eyeBlinkRight")]
_BROWS = [channel_index(n) for n in BROW_NAMES]
UPPER_IDX = [channel_index(n) for n in UPPER_FACE_NAMES]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, end) of each run of True."""
    padded = np.concatenate([[False], mask, [False]])
    d = np.diff(padded.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _running_median(x: np.ndarray, width: int) -> np.ndarray:
    half = width // 2
    padded = np.pad(x, half, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
    return np.median(windows, axis=1)


def blinks(frames: np.ndarray, fps: float) -> list[tuple[int, int, float]]:
    """Blinks as (first frame, end frame, duration s at half the peak excursion)."""
    lid = frames[:, _BLINK].mean(axis=1)
    excursion = lid - _running_median(lid, int(BASELINE_S * fps))
    out = []
    for a, b in _runs(excursion > BLINK_EXCURSION):
        peak = excursion[a:b].max()
        lo, hi = a, b
        while lo > 0 and excursion[lo - 1] > peak / 2:
            lo -= 1
        while hi < len(lid) and excursion[hi] > peak / 2:
            hi += 1
        out.append((int(lo), int(hi), (hi - lo) / fps))
    return out


def gaze(frames: np.ndarray) -> np.ndarray:
    """[frames, 2] gaze (horizontal, vertical) from the eyeLook channels, both eyes averaged."""
    c = {n: frames[:, channel_index(n)] for n in (
        "eyeLookOutLeft", "eyeLookInLeft", "eyeLookInRight", "eyeLookOutRight",
        "eyeLookUpLeft", "eyeLookDownLeft", "eyeLookUpRight", "eyeLookDownRight")}
    h = (c["eyeLookOutLeft"] - c["eyeLookInLeft"] + c["eyeLookInRight"] - c["eyeLookOutRight"]) / 2
    v = (c["eyeLookUpLeft"] - c["eyeLookDownLeft"] + c["eyeLookUpRight"] - c["eyeLookDownRight"]) / 2
    return np.stack([h, v], axis=1)


def gaze_shifts(frames: np.ndarray, fps: float) -> int:
    """Runs of fast gaze motion, not counting frames next to a blink (lids move the eyes)."""
    g = gaze(frames)
    speed = np.hypot(*np.diff(g, axis=0).T) * fps
    fast = speed > SACCADE_SPEED
    for a, b, _ in blinks(frames, fps):
        fast[max(0, a - 2):b + 1] = False
    return len(_runs(fast))


def clip_stats(frames: np.ndarray, fps: float) -> dict:
    """Counts and sums of one clip, to be pooled over many clips by ``pool_stats``."""
    frames = np.asarray(frames, dtype=np.float64)
    b = blinks(frames, fps)
    brow_speed = np.abs(np.diff(frames[:, _BROWS], axis=0)).mean(axis=1) * fps
    return {
        "seconds": len(frames) / fps,
        "blinks": len(b),
        "blink_seconds": float(sum(d for _, _, d in b)),
        "gaze_shifts": gaze_shifts(frames, fps),
        "brow_speed_sum": float(brow_speed.sum()),
        "brow_speed_frames": len(brow_speed),
        "upper_sum": frames[:, UPPER_IDX].sum(axis=0),
        "frames": len(frames),
    }


def pool_stats(stats: list[dict]) -> dict:
    """Pooled figures: blinks/min, mean blink duration (s), gaze shifts/min, brow speed (/s),
    mean upper-face activations (dict by channel name)."""
    if not stats:
        raise ValueError("no clips to pool")
    minutes = sum(s["seconds"] for s in stats) / 60.0
    n_blinks = sum(s["blinks"] for s in stats)
    frames = sum(s["frames"] for s in stats)
    upper = sum(s["upper_sum"] for s in stats) / frames
    return {
        "minutes": minutes,
        "blink_rate": n_blinks / minutes,
        "blink_duration": sum(s["blink_seconds"] for s in stats) / max(n_blinks, 1),
        "gaze_shift_rate": sum(s["gaze_shifts"] for s in stats) / minutes,
        "brow_speed": sum(s["brow_speed_sum"] for s in stats) / max(sum(s["brow_speed_frames"] for s in stats), 1),
        "upper_mean": {n: float(v) for n, v in zip(UPPER_FACE_NAMES, upper)},
    }
