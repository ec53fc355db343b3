"""F0 by windowed autocorrelation, vectorised in numpy: the emotion reader's fast pitch tracker.

Boersma (1993)'s method, the one Praat's "To Pitch (ac)" runs, cut to what the reader needs:

    audio (at RATE, resampled if not) --> Hann frames of 3 periods of the floor, centred on the given times
      -> normalised autocorrelation, divided by the window's own (Boersma's correction)
      -> the CANDIDATES strongest peaks in the lag range, parabolically interpolated, and an
         unvoiced candidate whose strength grows as the frame gets quiet
      -> the cheapest path through them (Viterbi: octave jumps and voicing changes cost)
      -> F0 in Hz per time, 0 where unvoiced

Every frame is one row of one FFT, and frames too quiet to be voiced skip it, so the cost is a
few array operations and one short loop (the path), about Praat's (benchmarks/pitch_tracker.py
times both and measures how far apart their tracks are). The constants are Praat's defaults, so
the two agree where the voice is clear. Why not Praat itself: praat-parselmouth is GPL-3, and this
project is MIT (docs/model.md, "The pitch tracker").
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.fft import irfft, next_fast_len, rfft

from emodiffusion.audio.loading import resample

VERSION = 1                  # bump when a change moves the tracks (the reader's training caches key on it)
RATE = 16000                 # Hz the tracker works at. Not lower: at 8 kHz a fricative's remaining
                             # band looks periodic (false voiced islands: the F0 spread of a
                             # window follows Praat's at r = 0.68, at 16 kHz 0.97), and a 550 Hz
                             # period (14.5 samples) is read an octave low
PERIODS = 3.0                # window length in periods of the pitch floor (Praat's)
CANDIDATES = 4               # voiced candidates kept per frame
FRAME_CHUNK = 1000           # frames whose spectra are taken at once (10 s at a 10 ms step; a 2-min block at once is ~200 MB)
SILENCE_THRESHOLD = 0.03     # frame peak / sound peak below this: silent (Praat's defaults below)
VOICING_THRESHOLD = 0.45
OCTAVE_COST = 0.01           # per octave above the floor: the higher of two equal candidates wins
OCTAVE_JUMP_COST = 0.35      # per octave of change between adjacent frames
VOICED_UNVOICED_COST = 0.14


def track_f0(audio: np.ndarray, sample_rate: int, times: np.ndarray, *, floor: float, ceiling: float,
             peak: float | None = None) -> np.ndarray:
    """F0 (Hz, 0 where unvoiced) at ``times`` (seconds) of a mono signal. ``peak``: the largest
    |sample - mean| the voicing threshold is relative to (default: this signal's; a block of a
    longer take passes the take's, so a quiet block is not judged against itself)."""
    if not 0 < floor < ceiling < RATE / 2:
        raise ValueError(f"need 0 < floor < ceiling < {RATE / 2:g} Hz, got floor {floor}, ceiling {ceiling}")
    times = np.asarray(times, dtype=np.float64)
    x = np.asarray(audio, dtype=np.float64)
    if x.ndim != 1 or times.ndim != 1:
        raise ValueError(f"track_f0 needs mono audio [samples] and times [frames], got shapes "
                         f"{list(x.shape)} and {list(times.shape)}")
    if sample_rate != RATE:
        x = resample(x, sample_rate, RATE).astype(np.float64)
    if peak is None:
        peak = float(np.max(np.abs(x - x.mean()))) if len(x) else 0.0
    if len(times) == 0 or peak <= 0:
        return np.zeros(len(times))
    quiet = _quiet_peak(floor, ceiling) * peak
    n = int(round(PERIODS / floor * RATE))
    starts = np.rint(times * RATE - n / 2).astype(np.int64)  # each frame's first sample, once for all chunks
    parts = []
    for i in range(0, len(times), FRAME_CHUNK):  # a chunk's frames and spectra at a time: flat memory
        s = starts[i:i + FRAME_CHUNK]
        lo = max(0, int(s.min()))
        r, local_peak = _autocorrelation(x[lo:int(s.max()) + n], s - lo, n, floor, quiet)
        parts.append((*_candidates(r, floor, ceiling), local_peak))
    freq, strength, local_peak = (np.concatenate(p) for p in zip(*parts))
    unvoiced = _unvoiced_strength(local_peak / peak)
    freq = np.concatenate([np.zeros((len(times), 1)), freq], axis=1)        # state 0: unvoiced
    strength = np.concatenate([unvoiced[:, None], strength], axis=1)
    return freq[np.arange(len(times)), _cheapest_path(freq, strength)]


def _unvoiced_strength(relative_peak: np.ndarray) -> np.ndarray:
    """The unvoiced candidate's strength: the voicing threshold, plus more the quieter the frame."""
    return VOICING_THRESHOLD + np.maximum(0.0, 2.0 - relative_peak / (SILENCE_THRESHOLD / (1.0 + VOICING_THRESHOLD)))


def _quiet_peak(floor: float, ceiling: float) -> float:
    """The relative local peak below which a frame is unvoiced whatever its autocorrelation: its
    unvoiced strength beats the strongest possible voiced candidate (r <= 1, plus the octave
    bonus) by more than two voicing changes cost (see _cheapest_path). Such frames skip the FFTs."""
    best_voiced = 1.0 + OCTAVE_COST * np.log2(ceiling / floor)  # r <= 1, plus the octave bonus
    # solve _unvoiced_strength(p) = best_voiced + 2 * VOICED_UNVOICED_COST for p, a little below
    excess = best_voiced + 2 * VOICED_UNVOICED_COST - VOICING_THRESHOLD
    return 0.99 * (2.0 - excess) * SILENCE_THRESHOLD / (1.0 + VOICING_THRESHOLD)


def _autocorrelation(x: np.ndarray, starts: np.ndarray, n: int, floor: float, quiet: float = 0.0):
    """Normalised autocorrelation up to the floor's lag ([T, lags], lag k at k / RATE s) and the
    local peak of each n-sample frame from ``starts`` (samples of x; zeros outside it). Frames whose
    local peak is below ``quiet`` get r = 0 (no FFT)."""
    max_lag = int(np.ceil(RATE / floor)) + 2
    # circular autocorrelation of length nfft: lag L also picks up lag nfft - L, where the window's
    # tails meet (Hann^2 below 2 % of its peak there for nfft >= 1.25 n); the window's own
    # autocorrelation, taken the same way, divides most of that back out
    nfft = next_fast_len(max(int(np.ceil(1.25 * n)), 2 * max_lag), real=True)
    pad_lo = max(0, -int(starts.min()))
    pad_hi = max(0, int(starts.max()) + n - len(x))
    xp = np.pad(x.astype(np.float32), (pad_lo, pad_hi))
    w = np.hanning(n + 2)[1:-1].astype(np.float32)             # no zero end points
    # Praat's DC: the mean within one longest period of the centre; its loudness: the windowed
    # frame within half a longest period of the centre (a sound that only enters at the window's
    # edge does not make the frame loud)
    period, half = int(round(RATE / floor)), int(round(0.5 * RATE / floor))
    dc_span = np.arange(max(0, n // 2 - period), min(n, n // 2 + period))
    peak_span = np.arange(max(0, n // 2 - half), min(n, n // 2 + half))
    # each frame's samples as rows of a strided view: one copy per gather, no index arrays of
    # [frames, n] (a quarter of the time, same values); frames a constant hop apart (the prosody
    # track's) are a strided slice of it, no copy at all
    at = starts + pad_lo
    dc = _rows(xp, len(dc_span), at + dc_span[0]).mean(axis=1, keepdims=True)
    peak_rows = _rows(xp, len(peak_span), at + peak_span[0])
    local_peak = np.abs((peak_rows - dc) * w[peak_span]).max(axis=1).astype(np.float64)
    r = np.zeros((len(starts), max_lag + 1))
    loud = np.flatnonzero(local_peak >= quiet)
    if len(loud):
        frames = sliding_window_view(xp, n)[at[loud]]   # a copy (fancy index): worked on in place
        frames -= dc[loud]
        frames *= w
        # float32: half the time of float64; r is compared at the 1e-3 level, not 1e-7
        spec = rfft(frames, nfft, axis=1)
        power = spec.real ** 2
        power += spec.imag ** 2
        acf = irfft(power, nfft, axis=1)[:, :max_lag + 1]
        spec_w = rfft(w, nfft)
        rw = irfft(spec_w.real ** 2 + spec_w.imag ** 2, nfft)[:max_lag + 1]
        energy = acf[:, :1]
        with np.errstate(divide="ignore", invalid="ignore"):
            r[loud] = np.where(energy > 0, acf / energy, 0.0) / (rw / rw[0])
    return r, local_peak


def _rows(x: np.ndarray, width: int, starts: np.ndarray) -> np.ndarray:
    """x[s:s + width] for each s of ``starts`` as rows [len(starts), width]: a strided view when the
    starts are evenly spaced, increasing and inside x, else a gather (which refuses starts outside x)."""
    view = sliding_window_view(x, width)
    if len(starts) > 1 and 0 <= starts[0] and starts[-1] < len(view):
        step = int(starts[1] - starts[0])
        if step > 0 and bool(np.all(np.diff(starts) == step)):
            return view[int(starts[0])::step][:len(starts)]
    return view[starts]


def _candidates(r: np.ndarray, floor: float, ceiling: float):
    """The CANDIDATES strongest local maxima of r in the lag range: (Hz, strength), [T, K] each;
    missing candidates have Hz 0 and strength -inf. Only the peaks are interpolated (a few per
    frame), not every lag."""
    lo = max(1, int(np.floor(RATE / ceiling)))
    hi = min(r.shape[1] - 2, int(np.ceil(RATE / floor)))
    mid = r[:, lo:hi + 1]
    is_peak = (mid > r[:, lo - 1:hi]) & (mid >= r[:, lo + 1:hi + 2]) & (mid > 0.5 * VOICING_THRESHOLD)
    t, j = np.nonzero(is_peak)
    lag = j + lo
    left, centre, right = r[t, lag - 1], r[t, lag], r[t, lag + 1]
    # a parabola through each peak and its neighbours: the lag and height between the samples
    d2 = 2 * centre - left - right
    shift = 0.5 * (right - left) / np.where(d2 > 0, d2, np.inf)
    height = centre + 0.25 * (right - left) * shift
    height = np.where(height > 1.0, 1.0 / np.maximum(height, 1.0), height)   # Praat's guard against > 1 at low energy
    hz = RATE / (lag + shift)
    ok = (hz >= floor) & (hz <= ceiling)
    # the octave cost counted up from the floor: Praat's path finder counts it down from the
    # ceiling, which lowers every voiced candidate by OCTAVE_COST * log2(ceiling / floor) against
    # the unvoiced one; measured both ways (docs/model.md, "The pitch tracker"), this way read better
    t, hz, score = t[ok], hz[ok], height[ok] + OCTAVE_COST * np.log2(hz[ok] / floor)
    # the K best of each frame: sort by frame, then by score (best first), and keep ranks < K
    order = np.lexsort((-score, t))
    t, hz, score = t[order], hz[order], score[order]
    first = np.searchsorted(t, t, side="left")
    rank = np.arange(len(t)) - first
    keep = rank < CANDIDATES
    freq = np.zeros((len(r), CANDIDATES))
    strength = np.full((len(r), CANDIDATES), -np.inf)
    freq[t[keep], rank[keep]] = hz[keep]
    strength[t[keep], rank[keep]] = score[keep]
    return freq, strength


def _cheapest_path(freq: np.ndarray, strength: np.ndarray) -> np.ndarray:
    """Viterbi over the candidates: the state per frame that minimises (transition costs - strengths).

    Where every voiced candidate is weaker than the unvoiced one by more than two voicing changes
    cost, unvoiced is on the best path whatever the neighbours (swapping it in gains more than the
    two changes it can add), so such frames (pauses) take one step, not S x S. The loop is plain
    Python: with S = 5 states, lists beat numpy calls on 5 x 5 arrays. Ties go to the lowest state
    (``list.index`` of the minimum)."""
    T, S = freq.shape
    voiced = freq > 0
    logf = np.log2(np.where(voiced, freq, 1.0))
    # into[t][j][i]: the cost from state i at frame t to state j at frame t + 1
    jump = OCTAVE_JUMP_COST * np.abs(logf[1:, :, None] - logf[:-1, None, :])
    change = voiced[1:, :, None] != voiced[:-1, None, :]
    both = voiced[1:, :, None] & voiced[:-1, None, :]
    into = np.where(both, jump, 0.0) + np.where(change, VOICED_UNVOICED_COST, 0.0)
    local_arr = np.where(np.isfinite(strength), -strength, np.inf)
    forced_arr = np.min(local_arr[:, 1:], axis=1) > local_arr[:, 0] + 2 * VOICED_UNVOICED_COST
    # lists for the loop: every state's costs where the frame is free, only those into unvoiced
    # where it is forced (half the conversion on speech with pauses)
    free_costs = iter(into[~forced_arr[1:]].tolist())
    forced_costs = iter(into[forced_arr[1:], 0].tolist())
    forced, local = forced_arr.tolist(), local_arr.tolist()
    inf = float("inf")
    delta = local[0]
    back: list[list[int]] = [[0] * S]
    for t in range(1, T):
        lt = local[t]
        if forced[t]:
            v = [d + c for d, c in zip(delta, next(forced_costs))]
            best = min(v)
            bi = v.index(best)
            delta = [best + lt[0]] + [inf] * (S - 1)
            back.append([bi] * S)
            continue
        nd, bk = [], []
        for cj, lj in zip(next(free_costs), lt):
            v = [d + c for d, c in zip(delta, cj)]
            best = min(v)
            bk.append(v.index(best))
            nd.append(best + lj)
        delta = nd
        back.append(bk)
    path = np.empty(T, dtype=np.int64)
    state = delta.index(min(delta))
    for t in range(T - 1, -1, -1):
        path[t] = state
        state = back[t][state]
    return path
