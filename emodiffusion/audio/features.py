"""Audio features on the animation grid: log-mel frames with torch's STFT (no torchaudio), their
alignment to the fps grid, and the loudness envelope per frame.

Time convention: animation frame k covers samples [k * spf, (k + 1) * spf), spf = sample_rate / fps
(640 at 16 kHz and 25 fps). The STFT pads both ends with ZEROS (not reflection), so a clip's
features are the same whether it is encoded alone or zero-padded inside a batch.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn


# A fixed affine map of log10-mel values: speech at normal level comes out with mean ~0, std ~1
# (measured on an LJSpeech clip: -1 for silence, up to ~3 for loud vowels).
LOG_MEL_FLOOR = 1e-5
LOG_MEL_OFFSET = 3.5
LOG_MEL_SCALE = 1.5


def hz_to_mel(hz: torch.Tensor | float) -> torch.Tensor:
    return 2595.0 * torch.log10(1.0 + torch.as_tensor(hz, dtype=torch.float64) / 700.0)


def mel_to_hz(mel: torch.Tensor) -> torch.Tensor:
    return 700.0 * (10.0 ** (mel / 2595.0) - 1.0)


def mel_filterbank(n_mels: int, n_fft: int, sample_rate: int, f_min: float = 0.0, f_max: float | None = None) -> torch.Tensor:
    """Triangular HTK-scale filters [n_mels, n_fft // 2 + 1], each normalised to unit area (Slaney)."""
    f_max = sample_rate / 2 if f_max is None else f_max
    if not 0 <= f_min < f_max <= sample_rate / 2:
        raise ValueError(f"mel filterbank: need 0 <= f_min < f_max <= {sample_rate / 2}, got {f_min}, {f_max}")
    bins = torch.linspace(0, sample_rate / 2, n_fft // 2 + 1, dtype=torch.float64)
    edges = mel_to_hz(torch.linspace(float(hz_to_mel(f_min)), float(hz_to_mel(f_max)), n_mels + 2, dtype=torch.float64))
    lower, centre, upper = edges[:-2, None], edges[1:-1, None], edges[2:, None]
    rising = (bins - lower) / (centre - lower)
    falling = (upper - bins) / (upper - centre)
    fb = torch.clamp(torch.minimum(rising, falling), min=0.0)
    fb = fb * (2.0 / (upper - lower))
    return fb.float()


class LogMel(nn.Module):
    """Audio [B, S] -> log-mel [B, 1 + S // hop, n_mels] (frame m centred on sample m * hop)."""

    def __init__(self, sample_rate: int = 16000, n_fft: int = 512, win_length: int = 400, hop_length: int = 160,
                 n_mels: int = 80, f_min: float = 0.0, f_max: float | None = None):
        super().__init__()
        if win_length > n_fft:
            raise ValueError(f"win_length {win_length} is longer than n_fft {n_fft}")
        self.sample_rate, self.n_fft, self.win_length, self.hop_length, self.n_mels = sample_rate, n_fft, win_length, hop_length, n_mels
        self.register_buffer("window", torch.hann_window(win_length), persistent=False)
        self.register_buffer("filters", mel_filterbank(n_mels, n_fft, sample_rate, f_min, f_max), persistent=False)

    def num_frames(self, num_samples: int) -> int:
        return 1 + num_samples // self.hop_length

    def forward(self, audio: torch.Tensor) -> torch.Tensor:
        if audio.ndim != 2:
            raise ValueError(f"audio must be [batch, samples], got {list(audio.shape)}")
        padded = F.pad(audio.float(), (self.n_fft // 2, self.n_fft // 2))
        spec = torch.stft(padded, self.n_fft, self.hop_length, self.win_length, self.window,
                          center=False, return_complex=True)
        power = spec.real.pow(2) + spec.imag.pow(2)            # [B, freq, frames]
        mel = torch.matmul(self.filters, power).transpose(1, 2)  # [B, frames, n_mels]
        logmel = torch.log10(mel.clamp_min(LOG_MEL_FLOOR))
        return (logmel + LOG_MEL_OFFSET) / LOG_MEL_SCALE


def align_to_frames(features: torch.Tensor, src_rate: float, dst_rate: float, num_frames: int) -> torch.Tensor:
    """Resample features [B, N, D] at ``src_rate`` frames/s onto ``num_frames`` frames at ``dst_rate``.

    An integer ratio r averages each group of r source frames (wav2vec2 at 50 Hz -> 25 fps:
    pairs); otherwise linear interpolation at the destination frames' centres. Missing frames at
    the end (the encoder's last window did not fit) repeat the last source frame.
    """
    B, N, D = features.shape
    if N == 0:
        raise ValueError("align_to_frames: no source frames")
    ratio = src_rate / dst_rate
    r = round(ratio)
    if abs(ratio - r) < 1e-9 and r >= 1:
        need = num_frames * r
        if N < need:
            features = torch.cat([features, features[:, -1:].expand(B, need - N, D)], dim=1)
        return features[:, :need].reshape(B, num_frames, r, D).mean(dim=2)
    pos = (torch.arange(num_frames, dtype=torch.float64, device=features.device) + 0.5) * ratio - 0.5
    pos = pos.clamp(0, N - 1)
    lo = pos.floor().long()
    hi = (lo + 1).clamp(max=N - 1)
    w = (pos - lo.to(pos.dtype)).to(features.dtype).view(1, -1, 1)
    return features[:, lo] * (1 - w) + features[:, hi] * w


def frames_for_samples(num_samples: int, sample_rate: int, fps: float) -> int:
    """Animation frames on the fps grid for ``num_samples`` of audio (as the corpus counts them)."""
    return int(round(num_samples * fps / sample_rate))


ENVELOPE_BLOCK = 8  # full windows of speech_envelope converted to float64 at once (about 300 KB)


# The loudness per frame: the pipeline's silence gate and the lip-sync metrics use it.
def speech_envelope(audio: np.ndarray, hop: float, frames: int | None = None) -> np.ndarray:
    """RMS loudness per animation frame of ``hop`` samples (``timing.samples_per_frame``): the
    window of frame k is centred on sample k * hop. Each window is converted to float64 on its
    own, so hours of float32 audio need no float64 copy of the whole."""
    audio = np.asarray(audio)
    n = frames if frames is not None else int(round(len(audio) / hop))
    half = int(round(hop))  # a window of two hops, centred on the frame time
    centres = np.rint(np.arange(n) * hop).astype(np.int64)  # round(k * hop), half to even as round() does
    out = np.zeros(n)
    full = (centres >= half) & (centres + half <= len(audio))  # windows inside the audio
    whole = np.flatnonzero(full)
    span = np.arange(2 * half)
    for a in range(0, len(whole), ENVELOPE_BLOCK):  # full windows a block at a time (flat memory)
        ks = whole[a:a + ENVELOPE_BLOCK]
        w = audio[(centres[ks] - half)[:, None] + span[None, :]].astype(np.float64)
        out[ks] = np.sqrt(np.mean(w * w, axis=1))
    for k in np.flatnonzero(~full):  # windows cut by the ends of the audio
        c = int(centres[k])
        w = audio[max(0, c - half):c + half].astype(np.float64)
        out[k] = np.sqrt(np.mean(w * w)) if w.size else 0.0
    return out


def stack_subframes(features: torch.Tensor, sub_frames: int, num_frames: int) -> torch.Tensor:
    """[B, >= num_frames * sub, D] -> [B, num_frames, sub * D]: the sub-frames of each frame side by side."""
    B, N, D = features.shape
    need = num_frames * sub_frames
    if N < need:
        features = F.pad(features, (0, 0, 0, need - N))
    return features[:, :need].reshape(B, num_frames, sub_frames * D)


def is_integer_ratio(a: float, b: float) -> bool:
    q = a / b
    return math.isclose(q, round(q), abs_tol=1e-9)
