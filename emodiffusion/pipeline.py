"""Speech in, blendshapes out: the inference pipeline behind ``emodiffusion animate``.

    audio file / array --(audio.loading: any rate, mono or stereo -> the model's rate, mono)
      -> windows of the training length (``plan_windows``)
      -> EmoDiffusion.generate per window, batch_windows windows at a time (models/emodiffusion.py)
      -> windows joined by a crossfade as they come (``WindowJoiner``, equal to ``join_windows``);
         mouth brought to rest in silence (``silence_gate``)
      -> resampled to the requested fps -> Animation (values [T, 51], fps)

Frames are on the model's own grid (``model.audio.fps``, 25 for the shipped one). The windows,
their overlap and the crossfade are in windows.py; the silence gate in silence.py.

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
from pathlib import Path

import numpy as np
import torch

from emodiffusion.animation import Animation, resample_linear
from emodiffusion.blendshapes import MODEL_51
from emodiffusion.audio.features import speech_envelope
from emodiffusion.audio.loading import AudioError, check_samples, load_audio, resample, to_mono
from emodiffusion.audio.phones import check_recogniser
from emodiffusion.emotion_steering import NO_EMOTION, condition, given_condition, request_for, window_condition
from emodiffusion.pipeline_settings import (DEFAULT_CHECKPOINT, MODEL_STEM, PipelineSettings, pipeline_folder,  # noqa: F401
                                            read_settings, write_pipeline_folder)
from emodiffusion.schedulers import SAMPLERS
from emodiffusion.silence import silence_gate
from emodiffusion.windows import WindowJoiner, plan_windows

DEFAULT_MAX_DURATION = 600.0  # seconds; longer audio needs an explicit --max-duration
PROGRESS_MIN_SECONDS = 60.0   # a progress bar for files longer than this (on a terminal)


# -- progress ---------------------------------------------------------------------------------------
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
        # nothing asked: no steering code runs (the audio-to-blendshape path stays ten modules)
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
