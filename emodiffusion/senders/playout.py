"""Sources to senders: an audio file at real-time pace, raw PCM from a pipe, an animation file.

Audio goes through emodiffusion.stream; its frames are queued to a paced sending thread that
sends frame k at t0 + delay + k / fps, t0 being when the first audio arrived. ``delay`` covers
the generator's look-ahead and compute (default: look-ahead + 150 ms); a frame ready after its
time is sent at once and counted as late. An animation file is replayed at its own frame rate.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from math import gcd
from pathlib import Path

import numpy as np

from emodiffusion.audio.loading import SAMPLE_RATE
from emodiffusion.senders.pacing import PacedSending, Pacer, PacingReport

ANIMATION_SUFFIXES = (".npy", ".npz", ".json", ".csv")
COMPUTE_MARGIN_S = 0.150
REPLAY_LEAD_S = 0.050   # the sending thread is running before a replay's frame 0 is due


@dataclass
class PlayoutResult:
    frames: int
    fps: float
    pacing: PacingReport
    clamped: int = 0


def is_animation_file(path: str | Path) -> bool:
    return Path(path).suffix.lower() in ANIMATION_SUFFIXES


def replay(anim, senders, *, delay_s: float = REPLAY_LEAD_S, clock=time.monotonic, sleep=time.sleep) -> PlayoutResult:
    """Send an Animation's frames at its frame rate."""
    sending = PacedSending(senders, Pacer(anim.fps, delay_s=delay_s, clock=clock, sleep=sleep)).start()
    sending.put(anim.values, anim.rotations)
    return PlayoutResult(anim.frames, anim.fps, sending.finish())


def _paced(senders, delay_s, clock, sleep) -> PacedSending:
    from emodiffusion.timing import FPS as MODEL_FPS

    return PacedSending(senders, Pacer(MODEL_FPS, delay_s=delay_s, clock=clock, sleep=sleep))


def stream_audio(audio: np.ndarray, generator, senders, *, chunk_ms: float = 20.0, delay_s: float | None = None,
                 clock=time.monotonic, sleep=time.sleep) -> PlayoutResult:
    """16 kHz audio fed to the StreamGenerator as if it arrived live, ``chunk_ms`` at a time."""
    delay = generator.lookahead_samples / SAMPLE_RATE + COMPUTE_MARGIN_S if delay_s is None else delay_s
    chunk = max(1, int(round(chunk_ms / 1000 * SAMPLE_RATE)))
    sending = _paced(senders, delay, clock, sleep).start()
    t0 = sending.pacer.t0
    for i in range(0, len(audio), chunk):
        arrives = t0 + min(i + chunk, len(audio)) / SAMPLE_RATE   # when its last sample exists live
        now = clock()
        if arrives > now:
            sleep(arrives - now)
        sending.put(generator.push(audio[i:i + chunk]))
    sending.put(generator.flush())
    return PlayoutResult(len(generator.needs), sending.pacer.fps, sending.finish(), generator.clamped)


class PcmResampler:
    """Streaming rate conversion for raw PCM: low-pass (when lowering the rate), then linear
    interpolation on the exact output grid; chunking changes the result by rounding only (1e-16)."""

    def __init__(self, rate_in: int, rate_out: int = SAMPLE_RATE):
        if rate_in <= 0:
            raise ValueError(f"--rate must be positive, got {rate_in}")
        g = gcd(rate_in, rate_out)
        self.up, self.down = rate_out // g, rate_in // g   # output j sits at input j * down / up
        self._fir = self._zi = None
        if rate_in > rate_out:
            from scipy.signal import firwin

            self._fir = firwin(63, 0.9 * rate_out / rate_in)
            self._zi = np.zeros(len(self._fir) - 1)
        self._tail = np.zeros(0)     # input samples from absolute index _base on
        self._base = 0
        self._j = 0                  # next output sample

    def push(self, x: np.ndarray) -> np.ndarray:
        if self.up == self.down:
            return x.astype(np.float32)
        x = np.asarray(x, np.float64)
        if self._fir is not None:
            from scipy.signal import lfilter

            x, self._zi = lfilter(self._fir, 1.0, x, zi=self._zi)
        buf = np.concatenate([self._tail, x])
        end = self._base + len(buf)
        # outputs whose two neighbouring inputs are here: floor(j * down / up) + 1 < end
        last = ((end - 1) * self.up - 1) // self.down if end > 1 else -1
        js = np.arange(self._j, max(self._j, last + 1))
        pos, frac = np.divmod(js * self.down, self.up)
        i = pos - self._base
        y = buf[i] * (1 - frac / self.up) + buf[np.minimum(i + 1, len(buf) - 1)] * (frac / self.up)
        self._j += len(js)
        keep = (self._j * self.down) // self.up - self._base
        self._tail, self._base = buf[keep:], self._base + keep
        return y.astype(np.float32)


def read_pcm(stream, generator, senders, *, rate: int = SAMPLE_RATE, chunk_bytes: int = 640,
             delay_s: float | None = None, clock=time.monotonic, sleep=time.sleep) -> PlayoutResult:
    """s16le mono PCM at ``rate`` from a binary stream until end of file, as it arrives."""
    delay = generator.lookahead_samples / SAMPLE_RATE + COMPUTE_MARGIN_S if delay_s is None else delay_s
    resampler = PcmResampler(int(rate))
    sending, odd = None, b""
    fd = stream.fileno() if hasattr(stream, "fileno") else None
    while True:
        data = os.read(fd, chunk_bytes) if fd is not None else stream.read(chunk_bytes)
        if not data:
            break
        if sending is None:   # the schedule starts when the first audio arrives
            sending = _paced(senders, delay, clock, sleep).start()
        data = odd + data
        n = len(data) // 2 * 2
        data, odd = data[:n], data[n:]
        if n:
            samples = np.frombuffer(data, dtype="<i2").astype(np.float32) / 32768.0
            sending.put(generator.push(resampler.push(samples)))
    if sending is None:
        raise ValueError("stdin: no audio arrived (expected raw s16le mono PCM)")
    if odd:
        raise ValueError("stdin: the PCM ended in half a sample (expected s16le: 2 bytes a sample)")
    sending.put(generator.flush())
    return PlayoutResult(len(generator.needs), sending.pacer.fps, sending.finish(), generator.clamped)
