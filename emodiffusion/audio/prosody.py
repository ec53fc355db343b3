"""Prosodic features of speech for reading its emotion: pitch, energy, rate, spectral tilt.

    audio (16 kHz mono) --pitch tracker--> F0 every hop (10 ms unless the reader says; 0 where unvoiced)
                        --short-time spectra--> energy (dB) and spectral tilt every hop
      -> ``ProsodyTrack``; ``SpeakerStats`` of the take (or of a reference clip of the same voice)
      -> ``windows_features``: one vector per window

Two pitch trackers (``PITCH_TRACKERS``), the same method: ``"autocorrelation"`` (audio/pitch.py,
numpy, MIT like the project, the default) and ``"praat"`` (Praat's "To Pitch (ac)" through
praat-parselmouth, GPL-3, the optional ``praat`` extra; the readers trained before the numpy
tracker existed use it). A reader records the tracker it was trained with.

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

import numbers
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.fft import rfft

from emodiffusion.audio.loading import resample
from emodiffusion.timing import SAMPLE_RATE

HOP_S = 0.01                 # the tracks' time step unless given (a reader records its own:
                             # ReaderConfig.track_hop_s)
PEAK_SMOOTH_S = 0.05         # the energy contour's smoothing span before its peaks are counted
PITCH_FLOOR_HZ = 60.0
PITCH_CEILING_HZ = 600.0
TILT_SPLIT_HZ = 1000.0       # tilt: energy above vs below (eGeMAPS' alpha ratio splits here too)
TILT_TOP_HZ = 5000.0
SILENCE_DB = 35.0            # frames this far below the take's loudest are pauses
MODES = ("absolute", "normalised", "hybrid")
PITCH_TRACKERS = ("autocorrelation", "praat")
TRACK_BLOCK_S = 120.0        # longer audio is tracked in blocks of this length (flat memory)
GRID_TOLERANCE_S = 1e-6     # Praat's frame times this close to a track time count as at it
TRACK_MARGIN_S = 2.0         # audio each block's pitch tracker sees beyond the block, either side
SPECTRUM_CHUNK = 1000        # track frames whose spectra are taken at once (10 s at a 10 ms step)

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


class ProsodyError(ValueError):
    """Audio the prosody tracker cannot work on (too short, wrong shape, no voice)."""


@dataclass
class ProsodyTrack:
    f0: np.ndarray        # [N] Hz, 0 where unvoiced
    energy: np.ndarray    # [N] dB re full scale
    tilt: np.ndarray      # [N] dB, energy 1-5 kHz minus 0-1 kHz
    hop_s: float = HOP_S  # frame k is centred at (k + 0.5) * hop_s

    @property
    def duration(self) -> float:
        return len(self.f0) * self.hop_s


def _semitones(hz: np.ndarray) -> np.ndarray:
    return 12.0 * np.log2(np.maximum(hz, 1e-6) / 100.0)


def check_hop(hop_s, where: str = "hop_s") -> float:
    """A track step: 5 to 50 ms (a pitch frame is 50 ms) and a whole number of samples at 16 kHz."""
    ok = (isinstance(hop_s, numbers.Real) and not isinstance(hop_s, bool) and 0.005 <= hop_s <= 0.05
          and abs(hop_s * SAMPLE_RATE - round(hop_s * SAMPLE_RATE)) < 1e-6)
    if not ok:
        raise ValueError(f"{where}: the track step must be 0.005 to 0.05 s and a whole number of samples "
                         f"at {SAMPLE_RATE} Hz, got {hop_s!r}")
    return float(hop_s)


def track(audio: np.ndarray, sample_rate: int, *, block_s: float = TRACK_BLOCK_S,
          pitch: str = "autocorrelation", hop_s: float = HOP_S) -> ProsodyTrack:
    """F0, energy and tilt every ``hop_s`` (10 ms unless given) of a mono float signal.

    Audio longer than ``block_s`` is tracked ``block_s`` at a time, so memory stays flat in its
    length (an hour tracked whole needs several GB of frames and spectra). Energy and tilt are
    per frame, so blocks give the same values. A pitch track depends on the sound it is given
    (its path, its thresholds relative to the sound's peak), so each block's pitch sees
    ``TRACK_MARGIN_S`` either side and the take's peak. The numpy tracker reads each frame at its
    own time and finds its path over the margins too: its blocks give the whole take's track
    (unless a voiced stretch with no pause runs past a margin). Praat's also needs the take's
    frame grid (``_praat_f0``); a take of a whole number of hops may then have its pitch read half
    a hop apart (tests/test_emotion_reader.py). Audio at another rate is resampled to 16 kHz first.
    """
    audio = np.asarray(audio)
    if audio.ndim != 1:
        raise ProsodyError(f"prosody needs mono audio [samples], got shape {list(audio.shape)}")
    if len(audio) < int(0.1 * sample_rate):
        raise ProsodyError(f"prosody needs at least 0.1 s of audio, got {len(audio) / sample_rate:.3f} s")
    if not block_s > 0:
        raise ValueError(f"block_s must be > 0, got {block_s}")
    if sample_rate != SAMPLE_RATE:
        # once for the take, not per block (a block's resampling would start between samples),
        # and on the hop grid the frames assume (a whole number of samples per hop)
        audio, sample_rate = resample(audio, sample_rate, SAMPLE_RATE), SAMPLE_RATE
    if pitch not in PITCH_TRACKERS:
        raise ValueError(f"pitch: must be one of {', '.join(PITCH_TRACKERS)}, got {pitch!r}")
    hop_s = check_hop(hop_s)
    n = int(len(audio) / (hop_s * sample_rate))
    per_block = max(1, int(round(block_s / hop_s)))
    if pitch == "praat":
        peak = None if per_block >= n else _global_peak(audio)
        f0_of = _praat_f0
    else:
        peak = _global_peak(audio)  # one take, one voicing threshold, however it is split
        f0_of = _autocorrelation_f0
    parts = [_track_frames(audio, sample_rate, a, min(n, a + per_block), peak=peak, f0_of=f0_of, hop_s=hop_s)
             for a in range(0, n, per_block)]
    f0, energy, tilt = (np.concatenate(x) for x in zip(*parts))
    return ProsodyTrack(f0=f0, energy=energy, tilt=tilt, hop_s=hop_s)


def _global_peak(audio: np.ndarray, chunk: int = 1 << 20) -> float:
    """The take's largest |sample - mean| (Praat's peak), read a chunk at a time (no float64 copy)."""
    mean = float(np.sum(audio, dtype=np.float64)) / len(audio)
    return max(float(np.max(np.abs(audio[i:i + chunk].astype(np.float64) - mean))) for i in range(0, len(audio), chunk))


def _track_frames(audio: np.ndarray, sample_rate: int, a: int, b: int, *, peak: float | None, f0_of, hop_s: float):
    """F0, energy and tilt of track frames [a, b) (frame k centred at (k + 0.5) * hop_s)."""
    energy, tilt = zip(*(_spectral_frames(audio, sample_rate, c, min(b, c + SPECTRUM_CHUNK), hop_s)
                         for c in range(a, b, SPECTRUM_CHUNK)))
    return f0_of(audio, sample_rate, a, b, peak, hop_s), np.concatenate(energy), np.concatenate(tilt)


def _autocorrelation_f0(audio: np.ndarray, sample_rate: int, a: int, b: int, peak: float, hop_s: float) -> np.ndarray:
    """audio/pitch.py's F0 at frames [a, b): the path is found over TRACK_MARGIN_S of frames either
    side too (their audio included), so a block's edge does not cut it where the take's would not."""
    from emodiffusion.audio.pitch import track_f0

    hop = int(round(hop_s * sample_rate))
    margin = int(round(TRACK_MARGIN_S / hop_s))
    first, last = max(0, a - margin), min(int(len(audio) / hop), b + margin)
    # the frames' audio, with a second to spare either side (a frame reaches 25 ms past its time)
    lo, hi = max(0, first * hop - sample_rate), min(len(audio), last * hop + sample_rate)
    times = (np.arange(first, last) + 0.5) * hop_s - lo / sample_rate
    f0 = track_f0(audio[lo:hi], sample_rate, times, floor=PITCH_FLOOR_HZ, ceiling=PITCH_CEILING_HZ, peak=peak)
    return f0[a - first:b - first]


def _praat_f0(audio: np.ndarray, sample_rate: int, a: int, b: int, peak: float | None, hop_s: float) -> np.ndarray:
    """Praat's F0 at frames [a, b). ``peak``: None for the whole take in one piece; else the
    take's peak from _global_peak."""
    try:
        import parselmouth
    except ImportError:  # not ProsodyError: the reader's caller must not take it for "no voice"
        raise ImportError("this reader was trained with Praat's pitch tracker (pitch = 'praat'), which needs "
                           "praat-parselmouth: pip install 'emodiffusion[praat]'") from None

    hop = int(round(hop_s * sample_rate))
    times = (np.arange(a, b) + 0.5) * hop_s
    if peak is None:
        lo, hi = 0, len(audio)
        sound = np.asarray(audio, dtype=np.float64)
    else:
        margin = int(TRACK_MARGIN_S * sample_rate)
        lo, hi = max(0, a * hop - margin), min(len(audio), b * hop + margin)
        # Praat centres its frames in the sound it gets: with lo on the hop grid and the block's
        # length equal to the take's modulo a hop, the block's frames fall on the take's times
        hi = lo + (hi - lo - len(audio) % hop) // hop * hop + len(audio) % hop
        sound = np.array(audio[lo:hi], dtype=np.float64)
        # Praat's silence and voicing thresholds are relative to the largest |sample - mean| of the
        # sound it is given: one sample at the take's peak, at the block's outer end (in the
        # margin, out of reach of the block's own frames), makes the block's peak the take's.
        end = 0 if lo > 0 else len(sound) - 1
        sound[end] = float(np.mean(sound)) + peak
    pitch = parselmouth.Sound(sound, sampling_frequency=sample_rate).to_pitch(
        time_step=hop_s, pitch_floor=PITCH_FLOOR_HZ, pitch_ceiling=PITCH_CEILING_HZ)
    xs, hz = pitch.xs() + lo / sample_rate, pitch.selected_array["frequency"]
    # Praat's frames sit on their own grid; take the first at or after each time (0 = unvoiced
    # stays 0). Where the grids coincide, "at" must not hang on the last bit of xs, which a
    # block's offset changes: times within 1 us of a frame take that frame.
    near = (np.clip(np.searchsorted(xs, times - GRID_TOLERANCE_S), 0, len(xs) - 1) if len(xs)
            else np.zeros(b - a, int))
    return hz[near].astype(np.float64) if len(xs) else np.zeros(b - a)


def _spectral_frames(audio: np.ndarray, sample_rate: int, a: int, b: int, hop_s: float):
    """Energy and tilt of track frames [a, b): per frame, so any split gives the same values. Kept
    to SPECTRUM_CHUNK frames at a time: a whole 120-s block's frames and spectra are hundreds of MB
    (10 min of audio: 601 MB peak against 463 MB, docs/inference.md "Long audio")."""
    hop = int(round(hop_s * sample_rate))
    # 25 ms Hann frames centred on the track's times: frame k reads samples from
    # k * hop + hop // 2 - win // 2, zeros outside the audio.
    win = int(0.025 * sample_rate)
    first = a * hop + hop // 2 - win // 2
    last = (b - 1) * hop + hop // 2 - win // 2 + win
    seg = np.zeros(last - first, dtype=np.float32)
    s0, s1 = max(0, first), min(len(audio), last)
    if s1 > s0:
        seg[s0 - first:s1 - first] = audio[s0:s1]
    # float32 FFTs (scipy's; half numpy's float64 time): levels in dB need no more digits
    frames = sliding_window_view(seg, win)[::hop][:b - a] * np.hanning(win).astype(np.float32)
    spec = rfft(frames, 512, axis=1)
    power = spec.real ** 2
    power += spec.imag ** 2
    power = power.astype(np.float64)
    freqs = np.fft.rfftfreq(512, 1.0 / sample_rate)
    low = power[:, (freqs > 50) & (freqs < TILT_SPLIT_HZ)].sum(1)
    high = power[:, (freqs >= TILT_SPLIT_HZ) & (freqs < min(TILT_TOP_HZ, sample_rate / 2))].sum(1)
    energy = 10.0 * np.log10(power.sum(1) / win + 1e-12)
    tilt = 10.0 * np.log10((high + 1e-12) / (low + 1e-12))
    return energy, tilt


@dataclass(frozen=True)
class SpeakerStats:
    """A voice's reference levels: from a neutral reference clip or the take itself."""

    f0_median: float      # semitones re 100 Hz
    f0_floor: float       # 5th percentile, semitones re 100 Hz
    energy_median: float  # dB, voiced frames
    tilt_median: float    # dB, voiced frames
    energy_max: float     # dB, the loudest frame (pause threshold)

    @classmethod
    def of(cls, tr: ProsodyTrack, where: str = "audio") -> "SpeakerStats":
        voiced = tr.f0 > 0
        if voiced.sum() < 5:
            raise ProsodyError(f"{where}: no voiced speech found (fewer than 5 voiced frames)")
        st = _semitones(tr.f0[voiced])
        return cls(float(np.median(st)), float(np.percentile(st, 5)), float(np.median(tr.energy[voiced])),
                   float(np.median(tr.tilt[voiced])), float(tr.energy.max()))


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
    rel = mode != "absolute"
    # every window's frames as a row of one [windows, longest] gather, ``valid`` where a frame is
    # the window's own (windows differ by a frame of rounding, and one may reach past the track):
    # a handful of array operations for all windows instead of a dozen per window
    a = np.array([int(start / hop) for start, _ in windows], dtype=np.int64).reshape(-1)
    b = np.maximum(a + 1, np.array([int(round(stop / hop)) for _, stop in windows], dtype=np.int64).reshape(-1))
    length = np.maximum(0, np.minimum(b, n) - a)
    span = np.arange(max(1, int(length.max(initial=0))))
    valid = span < length[:, None]
    idx = np.minimum(a[:, None] + span, max(n - 1, 0))
    voiced_all = tr.f0 > 0
    semis = _semitones(np.maximum(tr.f0, 1e-6))  # voiced F0 is >= the floor, so these are its semitones
    voiced = voiced_all[idx] & valid
    speech = (tr.energy > take.energy_max - SILENCE_DB)[idx] & valid
    st, en, tl = semis[idx], tr.energy[idx], tr.tilt[idx]
    count, talk = voiced.sum(1), speech.sum(1)
    out = np.zeros((len(windows), NUM_FEATURES))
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
