"""Curves sampled at arbitrary times -> the corpus's regular grid t = k / fps.

Captures come at 60 fps (Live Link Face, BEAT), 30 fps (EmoTalk, some Live Link takes) or any
rate (Audio2Face); 60 -> 25 has no integer ratio, so every grid frame is a linear interpolation
between the two source samples around it. The grid starts at the first source sample (t = 0) and
ends at the last grid point that is not after the last source sample: nothing is extrapolated.
"""

from __future__ import annotations

import numpy as np

from emodiffusion.timing import FPS

# Rounding slack so that a source sample at exactly k / fps (up to float error) counts as reaching k.
_EPS = 1e-6

#: A stretch between two kept source samples longer than this is reported as a gap (seconds).
GAP_SECONDS = 0.1


def grid_frame_count(last_time: float, fps: float) -> int:
    """Frames on the grid k / fps from 0 up to ``last_time`` (inclusive)."""
    if last_time < 0:
        raise ValueError(f"last sample time {last_time} is negative")
    return int(np.floor(last_time * fps + _EPS)) + 1


def _check_times(times: np.ndarray) -> np.ndarray:
    times = np.asarray(times, dtype=np.float64)
    if times.ndim != 1 or times.size == 0:
        raise ValueError(f"times must be a non-empty 1-D array, got shape {times.shape}")
    if abs(times[0]) > _EPS:
        raise ValueError(f"times must start at 0 (the first frame), got {times[0]}")
    if times.size > 1 and not np.all(np.diff(times) > 0):
        raise ValueError("times must be strictly increasing")
    return times


def resample_to_grid(times: np.ndarray, values: np.ndarray, fps: float = FPS) -> np.ndarray:
    """Linear interpolation of ``values`` [N, C] (sampled at ``times`` [N], seconds, starting at 0)
    onto the grid k / fps; returns [T, C] float32 with T = grid_frame_count(times[-1], fps)."""
    times = _check_times(times)
    values = np.asarray(values)
    if values.ndim != 2 or values.shape[0] != times.size:
        raise ValueError(f"values must be {times.size} x channels, got shape {values.shape}")
    frames = grid_frame_count(times[-1], fps)
    if times.size == 1:
        return np.repeat(values.astype(np.float32), frames, axis=0)
    grid = np.arange(frames, dtype=np.float64) / fps
    # Index of the source sample at or before each grid point, kept so that i + 1 exists.
    left = np.clip(np.searchsorted(times, grid + _EPS, side="right") - 1, 0, times.size - 2)
    t0, t1 = times[left], times[left + 1]
    weight = np.clip((grid - t0) / (t1 - t0), 0.0, 1.0)[:, None]
    src = values.astype(np.float64)
    out = src[left] * (1.0 - weight) + src[left + 1] * weight
    return out.astype(np.float32)


def gap_frames(times: np.ndarray, fps: float = FPS, gap_seconds: float = GAP_SECONDS) -> list[list[int]]:
    """Grid frames that fall inside stretches of more than ``gap_seconds`` without a source sample
    (dropped rows, tracking loss): [[first_frame, last_frame], ...], both inclusive.

    Those frames are interpolated across the gap; the importers record them so that users can
    see (and filter) frames that were not measured.
    """
    times = _check_times(times)
    out: list[list[int]] = []
    for i in np.flatnonzero(np.diff(times) > gap_seconds):
        first = int(np.floor(times[i] * fps + _EPS)) + 1       # first grid point after the sample
        last = int(np.ceil(times[i + 1] * fps - _EPS)) - 1     # last grid point before the next one
        if last >= first:
            out.append([first, last])
    return out
