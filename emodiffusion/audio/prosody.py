"""Prosody tracks of speech for reading its emotion: pitch, energy, spectral tilt.

    audio (16 kHz mono) --pitch tracker--> F0 every hop (10 ms unless the reader says; 0 where unvoiced)
                        --short-time spectra--> energy (dB) and spectral tilt every hop
      -> ``ProsodyTrack``; ``SpeakerStats`` of the take (or of a reference clip of the same voice)
      -> audio/prosody_features.py: one vector per reader window

Two pitch trackers (``PITCH_TRACKERS``), the same method: ``"autocorrelation"`` (audio/pitch.py,
numpy, MIT like the project, the default) and ``"praat"`` (Praat's "To Pitch (ac)" through
praat-parselmouth, GPL-3, the optional ``praat`` extra; the readers trained before the numpy
tracker existed use it). A reader records the tracker it was trained with.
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
PITCH_FLOOR_HZ = 60.0
PITCH_CEILING_HZ = 600.0
TILT_SPLIT_HZ = 1000.0       # tilt: energy above vs below (eGeMAPS' alpha ratio splits here too)
TILT_TOP_HZ = 5000.0
PITCH_TRACKERS = ("autocorrelation", "praat")
TRACK_BLOCK_S = 120.0        # longer audio is tracked in blocks of this length (flat memory)
GRID_TOLERANCE_S = 1e-6     # Praat's frame times this close to a track time count as at it
TRACK_MARGIN_S = 2.0         # audio each block's pitch tracker sees beyond the block, either side
SPECTRUM_CHUNK = 1000        # track frames whose spectra are taken at once (10 s at a 10 ms step)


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


def semitones(hz: np.ndarray) -> np.ndarray:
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
        st = semitones(tr.f0[voiced])
        return cls(float(np.median(st)), float(np.percentile(st, 5)), float(np.median(tr.energy[voiced])),
                   float(np.median(tr.tilt[voiced])), float(tr.energy.max()))
