"""Prosodic features per window: what the emotion reader reads (models/emotion_reader.py).

    ProsodyTrack + SpeakerStats (audio/prosody.py) -> ``reader_windows`` of the take
      -> ``windows_features``: one vector of NUM_FEATURES per window, every window at once

Three feature sets (``MODES``):
- ``"absolute"``: F0 in semitones re 100 Hz, energy in dB re full scale. The speaker dominates
  these (a female voice sits ~10 semitones above a male one), so they transfer badly.
- ``"normalised"``: every level is taken relative to the speaker: F0 in semitones re the
  speaker's median F0, energy in dB re the speaker's median voiced energy, tilt re the speaker's
  median tilt. The speaker's statistics come from a reference clip when one is given (a neutral
  take of the same voice), else from the take itself (running statistics over the whole take).
  Dynamics (range, slope, variability, rate, pause fraction) need no reference.
- ``"hybrid"``: as normalised, but the spectral tilt stays absolute (it does not depend on the
  gain, only on the voice's effort and the microphone).
"""

from __future__ import annotations

import numpy as np

from emodiffusion.audio.prosody import ProsodyTrack, SpeakerStats, semitones

PEAK_SMOOTH_S = 0.05         # the energy contour's smoothing span before its peaks are counted
SILENCE_DB = 35.0            # frames this far below the take's loudest are pauses
WINDOW_CHUNK = 256           # reader windows whose frames are gathered at once (2 min at a 0.5 s hop)
MODES = ("absolute", "normalised", "hybrid")

FEATURE_NAMES = (
    "f0_level",        # median F0 of the window's voiced frames (semitones; see MODES)
    "f0_above_floor",  # that median above the take's 5th F0 percentile (semitones)
    "f0_sd",           # standard deviation of F0 (semitones)
    "f0_range",        # 90th - 10th percentile of F0 (semitones)
    "f0_slope",        # least-squares slope of F0 over the window (semitones per second)
    "f0_delta",        # mean |F0 change| between adjacent voiced frames (semitones)
    "voiced",          # fraction of the window's frames that are voiced
    "energy_level",    # mean energy of voiced frames (dB; see MODES)
    "energy_sd",       # standard deviation of energy over non-pause frames (dB)
    "tilt",            # mean (energy above 1 kHz - below) over voiced frames (dB; see MODES)
    "rate",            # energy peaks (syllable nuclei) per second of non-pause speech
    "pauses",          # fraction of pause frames
)
NUM_FEATURES = len(FEATURE_NAMES)


def _smooth_frames(hop_s: float) -> int:
    """PEAK_SMOOTH_S in frames of the track, odd and at least 3: 5 at 10 ms, 3 (60 ms) at 20 ms;
    from 15 ms up the 3-frame floor makes it longer than PEAK_SMOOTH_S."""
    return max(3, int(round(PEAK_SMOOTH_S / hop_s)) | 1)


def _count_peaks(env: np.ndarray, min_rise_db: float = 3.0, width: int = 5) -> int:
    """Local maxima of a smoothed energy contour (a moving average over ``width`` frames) that
    stand min_rise_db above the dip before them (the dip: the lowest point since the last counted
    peak, or since the start)."""
    if len(env) < 3:
        return 0
    smooth = np.convolve(env, np.ones(width) / width, mode="same")
    inner = smooth[1:-1]
    maxima = np.flatnonzero((inner >= smooth[:-2]) & (inner > smooth[2:])) + 1
    if len(maxima) == 0:
        return 0
    # the lowest point of smooth[1..m] up to each maximum m, segment by segment: only the maxima
    # need a Python step (a few per window, not every frame)
    seg_min = np.minimum.reduceat(smooth[1:maxima[-1] + 1], np.concatenate([[0], maxima[:-1]]))
    peaks, low = 0, smooth[0]
    for m, lowest in zip(maxima.tolist(), seg_min.tolist()):
        low = min(low, lowest)
        if smooth[m] - low >= min_rise_db:
            peaks += 1
            low = smooth[m]
    return peaks


def window_features(tr: ProsodyTrack, start_s: float, stop_s: float, *, mode: str = "normalised",
                    speaker: SpeakerStats | None = None, take: SpeakerStats | None = None) -> np.ndarray:
    """[NUM_FEATURES] for the window [start_s, stop_s) of the track (``windows_features`` of one window)."""
    return windows_features(tr, [(start_s, stop_s)], mode=mode, speaker=speaker, take=take)[0]


def windows_features(tr: ProsodyTrack, windows, *, mode: str = "normalised", speaker: SpeakerStats | None = None,
                     take: SpeakerStats | None = None) -> np.ndarray:
    """[len(windows), NUM_FEATURES] for (start_s, stop_s) windows of the track.

    ``take`` holds the whole take's statistics (floor, pause threshold); ``speaker`` the levels
    the normalised features are relative to (default: the take's). The windows' frames are gathered
    into one array and every statistic is taken for all windows at once (masked where a frame is
    not voiced, not speech, or not the window's), but for the energy peaks, counted per window.
    """
    if mode not in MODES:
        raise ValueError(f"prosody mode must be one of {', '.join(MODES)}, got {mode!r}")
    take = take or SpeakerStats.of(tr)
    speaker = speaker or take
    hop, n = tr.hop_s, len(tr.f0)
    a = np.array([int(start / hop) for start, _ in windows], dtype=np.int64).reshape(-1)
    b = np.maximum(a + 1, np.array([int(round(stop / hop)) for _, stop in windows], dtype=np.int64).reshape(-1))
    outside = np.flatnonzero((a < 0) | (a >= n))
    if len(outside):
        start, stop = windows[int(outside[0])]
        raise ValueError(f"window {int(outside[0])} ({start:g}-{stop:g} s) starts outside the track (0-{n * hop:g} s)")
    # per frame, once for the track: semitones (voiced F0 is >= the floor, so these are its
    # semitones), voiced frames, speech (not pause) frames
    frames = (semitones(np.maximum(tr.f0, 1e-6)), tr.f0 > 0, tr.energy > take.energy_max - SILENCE_DB)
    out = np.zeros((len(windows), NUM_FEATURES))
    for c in range(0, len(windows), WINDOW_CHUNK):  # an hour's windows a chunk at a time: flat memory
        out[c:c + WINDOW_CHUNK] = _window_stats(tr, frames, a[c:c + WINDOW_CHUNK], b[c:c + WINDOW_CHUNK], mode,
                                                speaker, take)
    return out


def _window_stats(tr: ProsodyTrack, frames: tuple, a: np.ndarray, b: np.ndarray, mode: str,
                  speaker: SpeakerStats, take: SpeakerStats) -> np.ndarray:
    """windows_features of the windows of frames [a, b) (each starting inside the track)."""
    hop, n = tr.hop_s, len(tr.f0)
    semis, voiced_all, speech_all = frames
    rel = mode != "absolute"
    # every window's frames as a row of one [windows, longest] gather, ``valid`` where a frame is
    # the window's own (windows differ by a frame of rounding, and one may reach past the track):
    # a handful of array operations for all windows instead of a dozen per window
    length = np.minimum(b, n) - a
    span = np.arange(int(length.max(initial=1)))
    valid = span < length[:, None]
    idx = np.minimum(a[:, None] + span, n - 1)
    voiced = voiced_all[idx] & valid
    speech = speech_all[idx] & valid
    st, en, tl = semis[idx], tr.energy[idx], tr.tilt[idx]
    count, talk = voiced.sum(1), speech.sum(1)
    out = np.zeros((len(a), NUM_FEATURES))
    with np.errstate(divide="ignore", invalid="ignore"):  # rows without voiced frames are set below
        level, high, low = _masked_quantiles(st, voiced, count)
        m_st = _masked_mean(st, voiced, count)
        t = span * hop
        tc = np.where(voiced, t - _masked_mean(np.broadcast_to(t, st.shape), voiced, count)[:, None], 0.0)
        spread = (tc * tc).sum(1)
        # |F0 change| between adjacent frames of the window that are both voiced
        both = voiced[:, 1:] & voiced[:, :-1]
        change = np.abs(np.diff(st, axis=1))
        pitched = np.stack([
            level - (speaker.f0_median if rel else 0.0),
            level - take.f0_floor,
            np.sqrt(_masked_mean((st - m_st[:, None]) ** 2, voiced, count)),
            high - low,
            np.where(spread > 0, (tc * (st - m_st[:, None])).sum(1) / spread, 0.0),  # least-squares slope
            np.where(both.any(1), _masked_mean(change, both, both.sum(1)), 0.0),
        ], axis=1)
        out[:, [0, 1, 2, 3, 4, 5]] = np.where((count >= 3)[:, None], pitched, 0.0)
        out[:, 7] = np.where(count >= 3, _masked_mean(en, voiced, count) - (speaker.energy_median if rel else 0.0), 0.0)
        out[:, 9] = np.where(count >= 3, _masked_mean(tl, voiced, count)
                             - (speaker.tilt_median if mode == "normalised" else 0.0), 0.0)
        m_en = _masked_mean(en, speech, talk)
        out[:, 8] = np.where(talk > 1, np.sqrt(_masked_mean((en - m_en[:, None]) ** 2, speech, talk)), 0.0)
        out[:, 6] = count / length
        out[:, 11] = 1.0 - talk / length
    if mode == "absolute":
        out[count < 3, 0] = speaker.f0_median
    width = _smooth_frames(hop)
    for row, lo, k, spoken in zip(out, a.tolist(), length.tolist(), talk.tolist()):  # a few peaks per window
        row[10] = _count_peaks(tr.energy[lo:lo + k], width=width) / max(spoken * hop, 0.1)
    return out


def _masked_mean(x: np.ndarray, mask: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Per row, the mean of x where mask (count: mask's sum per row; NaN for an empty row)."""
    return np.where(mask, x, 0.0).sum(1) / count


def _masked_quantiles(x: np.ndarray, mask: np.ndarray, count: np.ndarray):
    """Per row, the median and the 90th and 10th percentiles of x where mask, as np.median and
    np.percentile's linear method give them (a row without a value gives inf or NaN: the caller
    masks such rows)."""
    ordered = np.sort(np.where(mask, x, np.inf), axis=1)
    last = np.maximum(count - 1, 0)
    rows = np.arange(len(x))

    def at(i):
        return ordered[rows, np.clip(i, 0, last)]

    half = count // 2
    median = np.where(count % 2 == 1, at(half), (at(half - 1) + at(half)) / 2)

    def percentile(q):  # numpy's "linear": the value at (count - 1) * q, between its neighbours
        virtual = last * q
        below = np.floor(virtual).astype(np.int64)
        gamma = virtual - below
        lo, hi = at(below), at(below + 1)
        diff = hi - lo
        return np.where(gamma >= 0.5, hi - diff * (1 - gamma), lo + diff * gamma)

    return median, percentile(0.9), percentile(0.1)


def reader_windows(duration_s: float, window_s: float, hop_s: float) -> list[tuple[float, float]]:
    """Windows of window_s every hop_s covering [0, duration_s] (one window if shorter)."""
    if duration_s <= window_s:
        return [(0.0, duration_s)]
    starts = list(np.arange(0.0, duration_s - window_s, hop_s)) + [duration_s - window_s]
    return [(float(s), float(s) + window_s) for s in starts]
