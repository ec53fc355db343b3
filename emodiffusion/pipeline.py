"""Speech in, blendshapes out: the inference pipeline behind ``emodiffusion animate``.

    audio file / array --(audio.loading: any rate, mono or stereo -> the model's rate, mono)
      -> windows of the training length (``plan_windows``)
      -> EmoDiffusion.generate per window, batch_windows windows at a time (models/emodiffusion.py)
      -> windows joined by a crossfade as they come (``WindowJoiner``, equal to ``join_windows``);
         mouth brought to rest in silence (``silence_gate``)
      -> resampled to the requested fps -> Animation (values [T, 51], fps)

Frames are on the model's own grid (``model.audio.fps``, 25 for the shipped one). Windows: the
model is trained on windows of ``window`` frames; longer audio is cut into windows that overlap
by ``overlap`` frames, the last aligned to the end so no window is shorter than the others. In
each overlap the earlier window fades out and the later fades in with weights
w(i) = (1 - cos(pi (i + 1) / (overlap + 1))) / 2, so the change across a join frame is bounded
by the larger of the two windows' own frame-to-frame changes plus |a - b| * max_i (w(i+1) - w(i)),
which for a 25-frame overlap is at most 6.3 % of the difference between the two windows there.

Hours of audio run in flat memory (no padded copy, windows joined as they come); files over a
minute get a progress bar on stderr when it is a terminal.

Beside the path, the emotion reader (models/emotion_reader.py) reads the voice's emotion per
window into Animation.emotion; with ``emotion="auto"`` or a blend it conditions the denoisers
(emotion_steering.py). A pipeline folder holds the model (``emodiffusion.safetensors`` + ``.json``),
``pipeline.json`` (``pipeline_settings.PipelineSettings``) and optionally the reader
(``emotion_reader.safetensors`` + ``.json``); ``from_pretrained`` / ``save_pretrained`` round trip it.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from emodiffusion.animation import Animation, resample_linear
from emodiffusion.blendshapes import MODEL_51
from emodiffusion.models.audio_encoder import speech_envelope
from emodiffusion.audio.loading import AudioError, check_samples, load_audio, resample, to_mono
from emodiffusion.audio.phones import check_recogniser
from emodiffusion.emotion_steering import NO_EMOTION, condition, given_condition, request_for, window_condition
from emodiffusion.pipeline_settings import (DEFAULT_CHECKPOINT, MODEL_STEM, PipelineSettings, pipeline_folder,  # noqa: F401
                                            read_settings, write_pipeline_folder)
from emodiffusion.schedulers import SAMPLERS

DEFAULT_MAX_DURATION = 600.0  # seconds; longer audio needs an explicit --max-duration
PROGRESS_MIN_SECONDS = 60.0   # a progress bar for files longer than this (on a terminal)


# -- windows ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Window:
    start: int
    stop: int

    @property
    def length(self) -> int:
        return self.stop - self.start


def plan_windows(frames: int, window: int, overlap: int) -> list[Window]:
    """Windows covering [0, frames): equal length ``window`` (one shorter window if frames < window)."""
    if frames <= 0:
        raise ValueError(f"nothing to animate: {frames} frames")
    if window <= 0 or not 0 <= overlap < window:
        raise ValueError(f"need window > 0 and 0 <= overlap < window, got window={window}, overlap={overlap}")
    if frames <= window:
        return [Window(0, frames)]
    hop = window - overlap
    starts = list(range(0, frames - window, hop)) + [frames - window]
    return [Window(s, s + window) for s in starts]


def crossfade_weights(n: int) -> np.ndarray:
    """Weights of the LATER window over an overlap of n frames (strictly between 0 and 1)."""
    i = np.arange(n, dtype=np.float64)
    return (1.0 - np.cos(np.pi * (i + 1) / (n + 1))) / 2.0


def crossfade(earlier: np.ndarray, later: np.ndarray) -> np.ndarray:
    """The overlap of two windows [n, C]: the earlier fades out while the later fades in (float64)."""
    wt = crossfade_weights(len(earlier))[:, None]
    return (1 - wt) * np.asarray(earlier, np.float64) + wt * np.asarray(later, np.float64)


def join_windows(windows: list[Window], outputs: list[np.ndarray], frames: int) -> np.ndarray:
    """Stitch per-window outputs [length, C] into one [frames, C] sequence (``WindowJoiner`` at once)."""
    if len(windows) != len(outputs):
        raise ValueError(f"{len(windows)} windows but {len(outputs)} outputs")
    joiner = WindowJoiner(windows, frames, outputs[0].shape[1])
    return np.concatenate([joiner.add(y) for y in outputs])


class WindowJoiner:
    """Windows joined one at a time, for audio of any length: frames are handed back as soon as no
    later window can reach them (they lie before the next window's start), so only the pending
    overlap is held (tests/test_long_audio.py checks it against a whole-sequence join)."""

    def __init__(self, windows: list[Window], frames: int, channels: int):
        self.windows, self.frames, self.channels = windows, frames, channels
        self.index = 0        # the next window to add
        self.done = 0         # frames [0, done) handed back
        self.covered = 0      # frames [done, covered) pending in self.tail (float64)
        self.tail = np.zeros((0, channels), dtype=np.float64)

    def add(self, y: np.ndarray) -> np.ndarray:
        """The next window's output [length, C] -> the frames that became final [k, C] (float32)."""
        if self.index >= len(self.windows):
            raise ValueError(f"all {len(self.windows)} windows were already added")
        w = self.windows[self.index]
        if y.shape != (w.length, self.channels):
            raise ValueError(f"window {w}: output shape {y.shape}, expected {(w.length, self.channels)}")
        buf = np.zeros((w.stop - self.done, self.channels), dtype=np.float64)
        buf[: self.covered - self.done] = self.tail
        n_overlap = max(0, self.covered - w.start)
        a = w.start - self.done
        if n_overlap:
            buf[a:a + n_overlap] = crossfade(buf[a:a + n_overlap], y[:n_overlap])
        buf[a + n_overlap:] = y[n_overlap:]
        self.covered = w.stop
        self.index += 1
        final = self.windows[self.index].start if self.index < len(self.windows) else self.frames
        k = final - self.done
        self.tail, self.done = buf[k:], final
        return buf[:k].astype(np.float32)


def progress_bar(iterable, *, seconds: float, enabled: bool | None = None, stream=None):
    """``iterable`` wrapped in a tqdm bar on stderr: by default only for audio longer than a minute
    and when stderr is a terminal (no bar lines in logs or pipes)."""
    stream = sys.stderr if stream is None else stream
    if enabled is None:
        enabled = seconds > PROGRESS_MIN_SECONDS and hasattr(stream, "isatty") and stream.isatty()
    if not enabled:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, desc=f"animating {seconds / 60:.1f} min", unit="batch", file=stream, leave=False)


# -- silence --------------------------------------------------------------------------------------
def silence_gate(frames: np.ndarray, envelope: np.ndarray, mouth: list[int], *,
                 floor_db: float = -50.0, relative_db: float = -35.0, ramp: int = 2) -> np.ndarray:
    """Bring the mouth to rest where the audio is silent.

    A frame is silent when its RMS is below ``floor_db`` dBFS and ``relative_db`` below the clip's
    loudest frame. Mouth channels move to 0 there, with a ``ramp``-frame linear fade on each side
    so the jaw closes and opens without a jump. The upper face is left alone: people blink and
    frown in silence too.
    """
    env = np.asarray(envelope, np.float64)
    if env.shape[0] != frames.shape[0]:
        raise ValueError(f"envelope has {env.shape[0]} frames, animation {frames.shape[0]}")
    gain = silence_gain(env, floor_db=floor_db, relative_db=relative_db, ramp=ramp)
    out = np.array(frames, dtype=np.float32, copy=True)
    out[:, mouth] *= gain[:, None].astype(np.float32)
    return out


def silence_gain(envelope: np.ndarray, *, floor_db: float = -50.0, relative_db: float = -35.0, ramp: int = 2,
                 peak_db=None) -> np.ndarray:
    """The mouth gain 0..1 per frame of ``silence_gate``.

    ``peak_db`` (a number or one per frame) replaces the loudest frame of ``envelope``: a stream
    knows only the audio heard so far (emodiffusion.stream passes the running peak).
    """
    db = 20 * np.log10(np.maximum(np.asarray(envelope, np.float64), 1e-10))
    peak = np.full_like(db, db.max(initial=-200.0)) if peak_db is None else np.broadcast_to(
        np.asarray(peak_db, np.float64), db.shape)
    silent = (db < floor_db) & np.where(peak > floor_db, db < peak + relative_db, True)
    keep = (~silent).astype(np.float64)
    if ramp > 0 and silent.any():
        # distance (in frames) to the nearest non-silent frame, capped: a soft gain 0..1
        idx = np.flatnonzero(keep > 0)
        dist = _nearest(np.arange(len(keep)), idx).astype(np.float64) if idx.size else np.full(len(keep), ramp + 1.0)
        return np.clip(1.0 - dist / (ramp + 1.0), 0.0, 1.0)
    return keep


def _nearest(pos: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Distance from each position to the nearest index in sorted ``idx``."""
    j = np.searchsorted(idx, pos)
    left = idx[np.clip(j - 1, 0, len(idx) - 1)]
    right = idx[np.clip(j, 0, len(idx) - 1)]
    return np.minimum(np.abs(pos - left), np.abs(right - pos))


# -- the pipeline -----------------------------------------------------------------------------------
class EmoDiffusionPipeline:
    def __init__(self, model, settings: PipelineSettings | None = None, device: str | torch.device = "cpu",
                 reader=None):
        self.model = model.to(device).eval()
        self.reader = reader  # models.emotion_reader.EmotionReader or None
        self.settings = settings or PipelineSettings()
        self.device = torch.device(device)

    @property
    def fps(self) -> float:
        """The model's frame rate: the rate it animates at and the default output rate."""
        return float(self.model.cfg.audio.fps)

    @property
    def sample_rate(self) -> int:
        return int(self.model.cfg.audio.sample_rate)

    # ---------------------------------------------------------------- files
    @classmethod
    def from_pretrained(cls, folder: str | Path, *, device: str | torch.device = "cpu") -> "EmoDiffusionPipeline":
        from emodiffusion.models.emodiffusion import load_emodiffusion

        folder = pipeline_folder(folder)  # a path, or a shipped pipeline's name
        from emodiffusion.models.emotion_reader import load_for_pipeline

        model = load_emodiffusion(folder / MODEL_STEM, device=device)
        if model.cfg.audio.phones:
            check_recogniser(str(folder))
        return cls(model, read_settings(folder), device, reader=load_for_pipeline(folder))

    @classmethod
    def from_run(cls, run_dir: str | Path, *, window_frames: int | None = None, **settings) -> "EmoDiffusionPipeline":
        """The model a finished ``emodiffusion train`` run wrote (``<out_dir>/emodiffusion``), animated
        in windows of its training length (saved with the model; ``window_frames`` for older runs)."""
        from emodiffusion.checkpoint import read_sidecar
        from emodiffusion.models.emodiffusion import load_emodiffusion

        stem = Path(run_dir) / MODEL_STEM
        saved = read_sidecar(stem, kind="emodiffusion").get("extra", {}).get("window_frames")
        if window_frames is None:
            if saved is None:
                raise ValueError(f"{stem}.json: the model was saved before its training window was; "
                                 "pass window_frames (the run's data.max_frames)")
            window_frames = int(saved)
        return cls(load_emodiffusion(stem), PipelineSettings(window_frames=window_frames, **settings))

    def save_pretrained(self, folder: str | Path, *, overwrite: bool = False) -> Path:
        folder = write_pipeline_folder(Path(folder), self.model, self.settings, overwrite=overwrite)
        if self.reader is not None:
            from emodiffusion.models.emotion_reader import FILE_STEM

            self.reader.save(folder / FILE_STEM, overwrite=overwrite)
        return folder

    # ---------------------------------------------------------------- inference
    def load(self, source, sample_rate: int | None = None, *, max_duration: float | None = DEFAULT_MAX_DURATION) -> np.ndarray:
        """A path or an array ([S] or [S, channels] at ``sample_rate``) -> mono float32 at the model's rate."""
        if isinstance(source, (str, Path)):
            return load_audio(source, self.sample_rate, max_duration=max_duration)
        if sample_rate is None:
            raise AudioError("an audio array needs its sample_rate")
        mono = to_mono(np.asarray(source, dtype=np.float32))
        check_samples(mono, where="audio array", max_duration=max_duration, sr=sample_rate)
        return resample(mono, sample_rate, self.sample_rate)

    def emotion_condition(self, emotion: str | None, intensity: float | None) -> tuple[int, float] | None:
        """A given emotion for ``generate_pieces`` (emodiffusion.stream), or None for audio only."""
        return given_condition(emotion, intensity, self.model.cfg.denoiser.emotion_conditioning)

    @torch.no_grad()
    def __call__(self, source, sample_rate: int | None = None, *, steps: int | None = None, seed: int = 0,
                 fps: float | None = None, emotion: str | None = None, intensity: float | None = None,
                 guidance_scale: float | None = None, temperature: float | None = None,
                 average: int | None = None, max_duration: float | None = DEFAULT_MAX_DURATION,
                 sampled_blinks: bool = False, sampler: str | None = None, progress: bool | None = None,
                 reference=None, read_emotion: bool = True) -> Animation:
        """An Animation at ``fps`` (default: the model's frame rate).

        ``emotion``: None (audio only), "auto" (what the reader heard), a name, or "name:weight"
        (a blend with what was read; emotion_steering). ``reference``: a neutral clip of the same
        voice (path or array at the model's rate) the reader takes the voice's levels from.
        ``read_emotion``: read the voice's emotion into ``Animation.emotion`` even when it does not
        steer. ``sampled_blinks``: for a central animation (temperature 0 or average > 1), whose
        eyelids average the blinks away, take the eyeBlink channels from a temperature-1 draw.
        ``sampler``: "ddim" or "dpmpp" (default: the settings'). ``progress``: a bar on stderr
        (None: for audio over a minute when stderr is a terminal)."""
        sampler = self._sampler(sampler)
        # nothing asked: no steering code runs (the audio-to-blendshape path stays six modules)
        request = NO_EMOTION if emotion is None and intensity is None else request_for(
            emotion, intensity, self.model.cfg.denoiser.emotion_conditioning)
        audio = self.load(source, sample_rate, max_duration=max_duration)
        sr, model_fps, s = self.sample_rate, self.fps, self.settings
        spf = self.model.audio_encoder.samples_per_frame
        frames = max(1, int(round(len(audio) / spf)))
        at = lambda frame: int(round(frame * spf))  # noqa: E731  (the first sample of a frame)
        windows = plan_windows(frames, s.window_frames, s.overlap_frames)
        reading = read_emotion or (request is not NO_EMOTION and request.needs_reader)
        track = self.read_emotion(audio, source, reference, max_duration) if reading else None
        if track is None and request.mode == "auto":
            request = NO_EMOTION  # nothing voiced to read: audio only
        cond = None if request.mode == "none" else condition(
            request, track, np.array([(w.start + w.length / 2) / model_fps for w in windows]))

        def samples(w: Window) -> np.ndarray:  # zeros past the end for this window only (no padded copy)
            piece = audio[at(w.start):at(w.stop)]
            return np.pad(piece, (0, at(w.stop) - at(w.start) - len(piece)))
        phones = self.model.audio_encoder.clip_phones(audio, frames)  # a phone front end's, whole clip, as trained

        def generate(temperature, average, progress) -> np.ndarray:  # every window, joined as they come
            gen = torch.Generator().manual_seed(int(seed))
            joiner = WindowJoiner(windows, frames, len(MODEL_51))
            parts: list[np.ndarray] = []  # final frames, in order: memory holds the result, not the windows
            for b in progress_bar(range(0, len(windows), s.batch_windows), seconds=len(audio) / sr, enabled=progress):
                chunk = windows[b:b + s.batch_windows]
                outputs = self.generate_pieces(
                    [samples(w) for w in chunk], phones=None if phones is None else [phones[w.start:w.stop] for w in chunk],
                    generator=gen, frames=[w.length for w in chunk], steps=steps, guidance_scale=guidance_scale,
                    temperature=temperature, average=average, sampler=sampler,
                    emotion=None if cond is None else window_condition(request, cond, b, b + len(chunk)))
                parts += [joiner.add(y) for y in outputs]
            return np.concatenate(parts)

        values = generate(temperature, average, progress)
        if s.silence_gate:
            env = speech_envelope(audio, spf, frames=frames)
            values = silence_gate(values, env, list(self.model.vae.regions.mouth), floor_db=s.silence_floor_db)
        # ARKit weights live in 0..1; the decoder is a regression head and can overshoot. The count
        # is kept on the result (and printed by the CLI) so nothing is hidden.
        clamped = int(np.count_nonzero((values < 0.0) | (values > 1.0)))
        excess = float(max(0.0, -values.min(), values.max() - 1.0))
        values = np.clip(values, 0.0, 1.0)
        t = s.temperature if temperature is None else temperature
        if sampled_blinks and (t == 0 or (s.average if average is None else average) > 1):
            # the same windows, condition and seed at temperature 1 (the emotion is not read again)
            blinks = [MODEL_51.index(n) for n in ("eyeBlinkLeft", "eyeBlinkRight")]
            values[:, blinks] = np.clip(generate(1.0, 1, False)[:, blinks], 0.0, 1.0)
        fps = model_fps if fps is None else float(fps)
        if fps != model_fps:
            values = resample_linear(values, model_fps, fps, max(1, int(round(len(audio) / sr * fps))))
        return Animation(values.astype(np.float32), fps, clamped=clamped, clamp_excess=excess, emotion=track)

    def read_emotion(self, audio: np.ndarray, source=None, reference=None,
                     max_duration: float | None = DEFAULT_MAX_DURATION):
        """The reader's EmotionTrack of ``audio`` (at the model's rate); None without a reader or voiced speech."""
        from emodiffusion.models.emotion_reader import read_track

        is_path = isinstance(reference, (str, Path))
        ref = None if reference is None else self.load(reference, None if is_path else self.sample_rate,
                                                       max_duration=max_duration)
        return read_track(self.reader, audio, self.sample_rate, reference=ref,
                          where=str(source) if isinstance(source, (str, Path)) else "audio")

    @torch.no_grad()
    def generate_pieces(self, pieces: list[np.ndarray], *, generator: torch.Generator, frames: list[int] | None = None,
                        steps: int | None = None, guidance_scale: float | None = None,
                        temperature: float | None = None, average: int | None = None,
                        emotion: tuple | None = None, sampler: str | None = None,
                        phones: list[np.ndarray] | None = None) -> list[np.ndarray]:
        """One model call for audio pieces at the model's rate -> [frames_i, 51] per piece.

        The offline pipeline passes its windows here, emodiffusion.stream its sliding windows.
        ``frames``: each piece's frame count (default: its whole frames); ``emotion``: None, or
        (label or labels [n] or soft weights [n, 9], intensity or intensities [n]); ``sampler``:
        "ddim" or "dpmpp" (default: the settings'); ``phones``: a phone front end's posteriors per piece.
        """
        s, spf = self.settings, self.model.audio_encoder.samples_per_frame
        frames = frames or [int(len(p) // spf) for p in pieces]
        lengths = torch.tensor([len(p) for p in pieces])
        batch = torch.zeros(len(pieces), int(lengths.max()))
        for i, p in enumerate(pieces):
            batch[i, : len(p)] = torch.from_numpy(np.asarray(p, dtype=np.float32))
        kw = {}
        if emotion is not None:
            emo, level = np.asarray(emotion[0]), np.broadcast_to(np.asarray(emotion[1], np.float32), (len(pieces),))
            kw = {"emotion": torch.full((len(pieces),), int(emo), dtype=torch.long) if emo.ndim == 0
                  else torch.from_numpy(emo.astype(np.int64 if emo.ndim == 1 else np.float32)),
                  "intensity": torch.from_numpy(level.copy())}
        if phones is not None:  # each piece's frames [frames_i, 40], zero past its end (masked)
            if [len(p) for p in phones] != list(frames):
                raise ValueError(f"phones: {[len(p) for p in phones]} frames for pieces of {list(frames)} frames")
            kw["phones"] = torch.from_numpy(np.stack([np.pad(p, ((0, max(frames) - len(p)), (0, 0))) for p in phones])).to(self.device)
        y, _ = self.model.generate(batch.to(self.device), lengths.to(self.device), num_frames=max(frames),
                                   steps=steps or s.steps, generator=generator,
                                   guidance_scale=s.guidance_scale if guidance_scale is None else guidance_scale,
                                   temperature=s.temperature if temperature is None else temperature,
                                   average=s.average if average is None else average,
                                   sampler=self._sampler(sampler), **kw)
        y = y.float().cpu().numpy()
        return [y[i, :f] for i, f in enumerate(frames)]

    def _sampler(self, sampler: str | None) -> str:
        sampler = self.settings.sampler if sampler is None else sampler
        if sampler not in SAMPLERS:
            raise ValueError(f"sampler must be one of {', '.join(SAMPLERS)}, got {sampler!r}")
        return sampler

    # For emodiffusion.evaluate: the Predictor protocol.
    name = "emodiffusion"

    def predict(self, audio: np.ndarray, frames: int, *, record=None, seed: int = 0,
                steps: int | None = None, temperature: float | None = None, average: int | None = None,
                emotion: str | None = None, intensity: float | None = None, sampler: str | None = None) -> np.ndarray:
        """[frames, 51] for ``audio`` at the model's rate: the last frame held (or frames cut) to match."""
        y = self(audio, self.sample_rate, seed=seed, steps=steps, temperature=temperature, average=average,
                 emotion=emotion, intensity=intensity, sampler=sampler, read_emotion=emotion is not None).values
        if y.shape[0] < frames:
            y = np.concatenate([y, np.repeat(y[-1:], frames - y.shape[0], axis=0)])
        return y[:frames]
