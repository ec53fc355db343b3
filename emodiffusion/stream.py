"""Streaming generation: audio in chunks of any size, frames out with a bounded look-ahead.

Offline generation (emodiffusion.pipeline) cuts the whole clip into long windows. A stream cannot
wait for 2 s of future audio, so it slides a window of the checkpoint's length along the audio
and keeps only a short segment near its end:

    window k: audio frames [e_k - W, e_k),   e_k = (k + 1) * hop + overlap + right
    segment k: frames [k * hop, (k + 1) * hop + overlap) of that window's output

Consecutive segments share ``overlap`` frames, joined by the offline crossfade
(windows.crossfade); the last ``right`` frames of each window are context only. Frame f is
final once the window ending hop + overlap + right frames after it is computed, so the audio it
depends on ends at most ``lookahead`` past the end of the frame (hop + overlap + right - 1 frames).

Each window starts DDIM from the same noise (a generator seeded with ``seed`` for every window):
neighbouring windows see nearly the same audio from the same start, so their segments agree
where they are crossfaded, and the output depends on the audio and the seed only, never on how
the audio was chunked. ``flush()`` at the end of the audio runs the last window (aligned to the
end, as offline) and returns the remaining frames: the frame count equals offline's.

The silence gate is offline's, with the loudest frame up to each frame in place of the clip's peak.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from emodiffusion.blendshapes import NUM_CHANNELS
from emodiffusion.pipeline import EmoDiffusionPipeline
from emodiffusion.silence import silence_gain
from emodiffusion.windows import crossfade
from emodiffusion.timing import FPS as MODEL_FPS, SAMPLE_RATE, SAMPLES_PER_FRAME as HOP_SAMPLES
DEFAULT_LOOKAHEAD_MS = 200.0
DEFAULT_STREAM_STEPS = 2    # DDIM steps: one window per 120 ms of audio must fit in real time on a busy machine
DEFAULT_STREAM_SAMPLER = "ddim"  # what the streaming figures were measured with, whatever pipeline.json says
GATE_RAMP = 2               # silence.silence_gate's ramp: the gate of frame f looks 2 frames ahead


@dataclass(frozen=True)
class StreamLayout:
    """Frames of audio per window step (hop), crossfade (overlap) and discarded context (right)."""
    window: int
    hop: int = 3
    overlap: int = 2
    right: int = 1

    @classmethod
    def for_lookahead(cls, window: int, lookahead_ms: float = DEFAULT_LOOKAHEAD_MS,
                      hop: int = 3, overlap: int = 2) -> "StreamLayout":
        ahead = int(math.floor(lookahead_ms / 1000.0 * MODEL_FPS + 1e-9))  # whole frames of look-ahead
        right = ahead + 1 - hop - overlap
        if hop < 1 or overlap < 0 or right < 0 or right < GATE_RAMP - overlap:
            raise ValueError(f"look-ahead {lookahead_ms:g} ms ({ahead} frames at {MODEL_FPS:g} fps) is too short for "
                             f"hop {hop} + overlap {overlap} frames and the silence gate; need at least "
                             f"{(hop + max(overlap, GATE_RAMP) - 1) * 1000 / MODEL_FPS:g} ms")
        if hop + overlap + right > window:
            raise ValueError(f"hop + overlap + right ({hop + overlap + right}) exceeds the window ({window} frames)")
        return cls(window, hop, overlap, right)

    @property
    def lookahead_frames(self) -> int:
        return self.hop + self.overlap + self.right - 1

    def window_end(self, k: int) -> int:
        return (k + 1) * self.hop + self.overlap + self.right


class StreamGenerator:
    """``push(samples)`` -> the frames that became final; ``flush()`` at the end of the audio.

    Samples are 16 kHz mono, float in -1..1 (int16 is scaled). Frames are float32 [n, 51] at the
    model's 25 fps, in blendshapes.MODEL_51 order. ``needs[f]`` records how many samples of audio
    frame f's values depend on, ``heard_at[f]`` how many had been pushed when it was returned.
    """

    def __init__(self, pipeline: EmoDiffusionPipeline, *, seed: int = 0, steps: int | None = DEFAULT_STREAM_STEPS,
                 emotion: str | None = None, intensity: float | None = None, temperature: float | None = None,
                 guidance_scale: float | None = None, average: int | None = None,
                 lookahead_ms: float = DEFAULT_LOOKAHEAD_MS, hop_frames: int = 3, overlap_frames: int = 2,
                 sampler: str | None = DEFAULT_STREAM_SAMPLER):
        if pipeline.fps != MODEL_FPS or pipeline.sample_rate != SAMPLE_RATE:
            raise ValueError(f"streaming needs a {MODEL_FPS:g} fps, {SAMPLE_RATE} Hz model; this one runs at "
                             f"{pipeline.fps:g} fps, {pipeline.sample_rate} Hz")
        if pipeline.model.cfg.audio.phones:  # decoding each sliding window would blow the real-time budget
            raise ValueError("streaming does not run a model with model.audio.phones (its phone recogniser decodes "
                             "whole clips: 0.06 s per second of audio); use emodiffusion animate, or a model without it")
        self.pipeline = pipeline
        self.layout = StreamLayout.for_lookahead(pipeline.settings.window_frames, lookahead_ms, hop_frames, overlap_frames)
        self.seed = int(seed)
        self._gen_kw = dict(steps=steps, guidance_scale=guidance_scale, temperature=temperature, average=average,
                            emotion=pipeline.emotion_condition(emotion, intensity), sampler=sampler)
        self._mouth = list(pipeline.model.vae.regions.mouth)
        self._buf = np.zeros(SAMPLE_RATE * 8, np.float32)
        self._base = 0          # absolute sample index of _buf[0]
        self._len = 0           # valid samples in _buf
        self._k = 0             # next regular window
        self._emitted = 0       # frames returned so far
        self._pending: np.ndarray | None = None   # the last segment's crossfade tail (float64)
        self._ready: list[np.ndarray] = []        # joined frames not gated yet (float32 rows)
        self._ready_needs: list[int] = []
        self._env: list[float] = []               # speech envelope per frame, as offline computes it
        self._peak_db: list[float] = []           # running loudest frame (dB) up to each frame
        self.needs: list[int] = []
        self.heard_at: list[int] = []
        self.finished = False
        self.clamped = 0

    @property
    def heard(self) -> int:
        """Samples pushed so far."""
        return self._base + self._len

    @property
    def lookahead_samples(self) -> int:
        return self.layout.lookahead_frames * HOP_SAMPLES

    # ------------------------------------------------------------------ input
    def push(self, samples) -> np.ndarray:
        if self.finished:
            raise RuntimeError("push() after flush(): start a new StreamGenerator for new audio")
        x = np.asarray(samples)
        if x.ndim != 1:
            raise ValueError(f"push() takes mono samples [n], got shape {x.shape}")
        if x.dtype == np.int16:
            x = x.astype(np.float32) / 32768.0
        elif not np.issubdtype(x.dtype, np.floating):
            raise ValueError(f"push() takes float samples in -1..1 or int16, got dtype {x.dtype}")
        x = x.astype(np.float32, copy=False)
        if not np.isfinite(x).all():
            raise ValueError("push(): samples contain NaN or infinity")
        self._append(x)
        return self._advance(final=False)

    def flush(self) -> np.ndarray:
        """End of the audio: the remaining frames (the total equals offline's frame count)."""
        if self.finished:
            return np.zeros((0, NUM_CHANNELS), np.float32)
        self.finished = True
        if self.heard == 0:
            raise ValueError("flush(): no audio was pushed")
        return self._advance(final=True)

    def _append(self, x: np.ndarray) -> None:
        if self._len + len(x) > len(self._buf):
            # drop audio no window or envelope will read again, then grow if still short
            keep_from = max(0, min(self._k * self.layout.hop - self.layout.window, self._emitted - 2) * HOP_SAMPLES
                            - HOP_SAMPLES)
            drop = max(0, min(keep_from - self._base, self._len))
            if drop:
                self._buf[: self._len - drop] = self._buf[drop:self._len]
                self._base += drop
                self._len -= drop
            if self._len + len(x) > len(self._buf):
                grown = np.zeros(max(2 * len(self._buf), self._len + len(x)), np.float32)
                grown[: self._len] = self._buf[: self._len]
                self._buf = grown
        self._buf[self._len:self._len + len(x)] = x
        self._len += len(x)

    def _audio(self, start: int, stop: int) -> np.ndarray:
        """Absolute samples [start, stop); zeros past the end (the offline padding)."""
        if start < self._base:
            raise AssertionError(f"audio from sample {start} was dropped (kept from {self._base})")
        out = np.zeros(stop - start, np.float32)
        have = self._buf[start - self._base:min(stop, self.heard) - self._base]
        out[: len(have)] = have
        return out

    # ------------------------------------------------------------------ generation
    def _window(self, start: int, stop: int) -> np.ndarray:
        gen = torch.Generator().manual_seed(self.seed)   # the same starting noise for every window
        return self.pipeline.generate_pieces([self._audio(start * HOP_SAMPLES, stop * HOP_SAMPLES)],
                                             generator=gen, **self._gen_kw)[0].astype(np.float64)

    def _take(self, seg: np.ndarray, final_count: int, needs: int) -> None:
        """Join a segment onto the stream: its first ``final_count`` frames become final."""
        if self._pending is not None:
            n = len(self._pending)
            seg = np.concatenate([crossfade(self._pending, seg[:n]), seg[n:]])
        rows = seg[:final_count].astype(np.float32)
        self._ready += list(rows)
        self._ready_needs += [needs] * len(rows)
        self._pending = seg[final_count:] if final_count < len(seg) else None

    def _advance(self, final: bool) -> np.ndarray:
        lay, W = self.layout, self.layout.window
        total = max(1, int(round(self.heard / HOP_SAMPLES))) if final else None
        limit = total if final else self.heard // HOP_SAMPLES   # whole frames of audio available
        while lay.window_end(self._k) <= limit:
            e = lay.window_end(self._k)
            y = self._window(max(0, e - W), e)
            s0 = self._k * lay.hop - max(0, e - W)
            self._take(y[s0:s0 + lay.hop + lay.overlap], lay.hop, e * HOP_SAMPLES)
            self._k += 1
        if final:
            done = self._k * lay.hop   # frames [0, done) are joined or pending only in the overlap
            if done < total:
                y = self._window(max(0, total - W), total)
                self._take(y[done - max(0, total - W):], total - done, self.heard)
        return self._emit(total)

    def _emit(self, total: int | None) -> np.ndarray:
        """Gate and return the joined frames whose envelope context has been heard."""
        # frame k's envelope reads audio up to (k + 1) hops: computable for the whole frames heard
        known = total if total is not None else (self.heard // HOP_SAMPLES)
        while len(self._env) < known:
            k = len(self._env)
            c = k * HOP_SAMPLES
            lo, hi = max(0, c - HOP_SAMPLES), min(c + HOP_SAMPLES, self.heard)
            w = self._audio(lo, hi).astype(np.float64) if hi > lo else np.zeros(0)
            self._env.append(float(np.sqrt(np.mean(w * w))) if w.size else 0.0)
            db = 20 * np.log10(max(self._env[-1], 1e-10))
            self._peak_db.append(max(db, self._peak_db[-1]) if self._peak_db else db)
        start = self._emitted
        n = len(self._ready)
        if total is None:   # the gate of frame f reads envelope frames up to f + ramp
            n = min(n, max(0, len(self._env) - GATE_RAMP - start))
        if n <= 0:
            return np.zeros((0, NUM_CHANNELS), np.float32)
        values = np.stack(self._ready[:n]).astype(np.float32)
        if self.pipeline.settings.silence_gate:
            lo, hi = max(0, start - GATE_RAMP), min(len(self._env), start + n + GATE_RAMP)
            # each frame's peak is the loudest frame up to itself: fixed by its position, not by chunking
            gain = silence_gain(np.asarray(self._env[lo:hi]), floor_db=self.pipeline.settings.silence_floor_db,
                                ramp=GATE_RAMP, peak_db=np.asarray(self._peak_db[lo:hi]))[start - lo:start - lo + n]
            values[:, self._mouth] *= gain[:, None].astype(np.float32)
        self.clamped += int(np.count_nonzero((values < 0.0) | (values > 1.0)))
        values = np.clip(values, 0.0, 1.0)
        env_need = [min(self.heard, (f + GATE_RAMP + 1) * HOP_SAMPLES) for f in range(start, start + n)]
        self.needs += [max(a, b) for a, b in zip(self._ready_needs[:n], env_need)]
        self.heard_at += [self.heard] * n
        del self._ready[:n], self._ready_needs[:n]
        self._emitted += n
        return values


def stream_frames(pipeline: EmoDiffusionPipeline, audio: np.ndarray, chunk: int, **kw) -> np.ndarray:
    """All frames of 16 kHz ``audio`` pushed ``chunk`` samples at a time (tests, benchmarks)."""
    gen = StreamGenerator(pipeline, **kw)
    parts = [gen.push(audio[i:i + chunk]) for i in range(0, len(audio), chunk)]
    return np.concatenate(parts + [gen.flush()])


class StreamPredictor:
    """emodiffusion.evaluate's Predictor protocol over the stream, so any benchmark that scores the
    offline pipeline (FBE, the real-speech lip-sync AUC) can score streamed generation as well."""

    name = "emodiffusion-stream"

    def __init__(self, pipeline: EmoDiffusionPipeline, *, chunk: int = 320, **stream_kw):
        self.pipeline, self.chunk, self.stream_kw = pipeline, int(chunk), stream_kw

    def predict(self, audio: np.ndarray, frames: int, *, record=None, seed: int = 0, steps: int | None = None,
                emotion: str | None = None, intensity: float | None = None, **_) -> np.ndarray:
        kw = {**self.stream_kw, "seed": seed, "emotion": emotion, "intensity": intensity}
        if steps is not None:
            kw["steps"] = steps
        y = stream_frames(self.pipeline, np.asarray(audio, np.float32), self.chunk, **kw)
        if y.shape[0] < frames:
            y = np.concatenate([y, np.repeat(y[-1:], frames - y.shape[0], axis=0)])
        return y[:frames]
