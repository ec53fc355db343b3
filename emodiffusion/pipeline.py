"""Speech in, blendshapes out: the inference pipeline behind ``emodiffusion animate``.

    audio file / array --(audio.loading: any rate, mono or stereo -> 16 kHz mono)
      -> windows of the training length (windowing.plan_windows)
      -> EmoDiffusion.generate per window, batch_windows windows at a time (models/pipeline.py)
      -> windows joined by a crossfade as they come (windowing.WindowJoiner); mouth brought to
         rest in silence (windowing; the loudness envelope computed chunk by chunk, long_audio)
      -> resampled to the requested fps -> Animation (values [T, 51], fps)

A pipeline folder holds ``emodiffusion.safetensors`` + ``emodiffusion.json`` (the model) and
``pipeline.json`` (the inference settings below); ``from_pretrained`` / ``save_pretrained`` round
trip it.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch

from emodiffusion import fileio
from emodiffusion.animation import Animation
from emodiffusion.audio.loading import SAMPLE_RATE, AudioError, check_samples, load_audio, resample, to_mono
from emodiffusion.blendshapes import MODEL_51
from emodiffusion.diffusion import SAMPLERS
from emodiffusion.emotions import EMOTIONS, normalize_emotion
from emodiffusion.export.files import resample_linear
from emodiffusion.long_audio import chunked_envelope, progress_bar
from emodiffusion.windowing import WindowJoiner, plan_windows, silence_gate

PIPELINE_JSON = "pipeline.json"
MODEL_STEM = "emodiffusion"
MODEL_FPS = 25.0
DEFAULT_MAX_DURATION = 600.0  # seconds; longer audio needs an explicit --max-duration


@dataclass
class PipelineSettings:
    window_frames: int = 100        # the training crop length
    overlap_frames: int = 25        # 1 s of crossfade between windows
    steps: int = 50                 # sampling steps
    sampler: str = "ddim"           # "ddim" or "dpmpp" (DPM-Solver++(2M)): emodiffusion.diffusion.SAMPLERS
    temperature: float = 1.0        # scale of DDIM's starting noise (0: one central animation)
    average: int = 1                # > 1: the frame-wise mean of this many samples (the central animation)
    silence_gate: bool = True
    silence_floor_db: float = -50.0
    batch_windows: int = 16         # windows generated together
    trained_on: dict = field(default_factory=dict)   # corpus, command, date: for the record

    @classmethod
    def from_json(cls, d: dict, where: str) -> "PipelineSettings":
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
        s = cls(**d)
        if not (s.window_frames > 0 and 0 <= s.overlap_frames < s.window_frames):
            raise ValueError(f"{where}: need window_frames > 0 and 0 <= overlap_frames < window_frames")
        if s.sampler not in SAMPLERS:
            raise ValueError(f"{where}: sampler must be one of {', '.join(SAMPLERS)}, got {s.sampler!r}")
        if not (isinstance(s.average, int) and s.average >= 1):
            raise ValueError(f"{where}: average must be an integer >= 1, got {s.average!r}")
        return s


class EmoDiffusionPipeline:
    def __init__(self, model, settings: PipelineSettings | None = None, device: str | torch.device = "cpu"):
        self.model = model.to(device).eval()
        self.settings = settings or PipelineSettings()
        self.device = torch.device(device)

    # ---------------------------------------------------------------- files
    @classmethod
    def from_pretrained(cls, folder: str | Path, *, device: str | torch.device = "cpu") -> "EmoDiffusionPipeline":
        from emodiffusion.models.pipeline import load_emodiffusion

        folder = Path(folder)
        if not folder.is_dir():
            raise FileNotFoundError(f"{folder}: no such pipeline folder")
        settings_path = folder / PIPELINE_JSON
        settings = PipelineSettings()
        if settings_path.exists():
            try:
                settings = PipelineSettings.from_json(json.loads(settings_path.read_text()), str(settings_path))
            except json.JSONDecodeError as exc:
                raise ValueError(f"{settings_path}: not valid JSON ({exc})") from None
        return cls(load_emodiffusion(folder / MODEL_STEM, device=device), settings, device)

    @classmethod
    def from_run(cls, run_dir: str | Path, *, window_frames: int = 100, **settings) -> "EmoDiffusionPipeline":
        """The model a finished ``emodiffusion train`` run wrote (``<out_dir>/emodiffusion``)."""
        from emodiffusion.models.pipeline import load_emodiffusion

        stem = Path(run_dir) / MODEL_STEM
        return cls(load_emodiffusion(stem), PipelineSettings(window_frames=window_frames, **settings))

    def save_pretrained(self, folder: str | Path, *, overwrite: bool = False) -> Path:
        from emodiffusion.checkpoint import save_module

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        save_module(folder / MODEL_STEM, self.model, kind="emodiffusion", config=self.model.cfg.to_json(),
                    overwrite=overwrite)
        fileio.write_json(folder / PIPELINE_JSON, asdict(self.settings), overwrite=overwrite)
        return folder

    # ---------------------------------------------------------------- inference
    def load(self, source, sample_rate: int | None = None, *, max_duration: float | None = DEFAULT_MAX_DURATION) -> np.ndarray:
        """A path or an array ([S] or [S, channels] at ``sample_rate``) -> 16 kHz mono float32."""
        if isinstance(source, (str, Path)):
            return load_audio(source, SAMPLE_RATE, max_duration=max_duration)
        if sample_rate is None:
            raise AudioError("an audio array needs its sample_rate")
        mono = to_mono(np.asarray(source, dtype=np.float32))
        check_samples(mono, where="audio array", max_duration=max_duration, sr=sample_rate)
        return resample(mono, sample_rate, SAMPLE_RATE)

    @torch.no_grad()
    def __call__(self, source, sample_rate: int | None = None, *, steps: int | None = None, seed: int = 0,
                 fps: float = MODEL_FPS, emotion: str | None = None, intensity: float | None = None,
                 guidance_scale: float | None = None, temperature: float | None = None,
                 average: int | None = None, max_duration: float | None = DEFAULT_MAX_DURATION,
                 sampler: str | None = None, progress: bool | None = None) -> Animation:
        """``progress``: a bar on stderr (None: for audio over a minute when stderr is a terminal)."""
        audio = self.load(source, sample_rate, max_duration=max_duration)
        sampler = self.settings.sampler if sampler is None else sampler
        if sampler not in SAMPLERS:
            raise ValueError(f"sampler must be one of {', '.join(SAMPLERS)}, got {sampler!r}")
        hop = int(SAMPLE_RATE / MODEL_FPS)
        frames = max(1, int(round(len(audio) / hop)))
        s = self.settings
        windows = plan_windows(frames, s.window_frames, s.overlap_frames)
        emo_t = inten_t = None
        if emotion is not None or intensity is not None:
            if not self.model.cfg.denoiser.emotion_conditioning:
                raise ValueError("this checkpoint was trained without emotion conditioning: "
                                 "--emotion/--intensity need a model trained with denoiser.emotion_conditioning=true")
            if emotion is None:
                raise ValueError("--intensity needs --emotion")
            name = normalize_emotion(emotion)
            level = 1.0 if intensity is None else float(intensity)
            if not 0.0 <= level <= 1.0:
                raise ValueError(f"intensity must be in 0..1, got {intensity}")
            emo_t, inten_t = EMOTIONS.index(name), level
        gen = torch.Generator().manual_seed(int(seed))
        joiner = WindowJoiner(windows, frames, len(MODEL_51))
        parts: list[np.ndarray] = []  # final frames, in order: memory holds the result, not the windows
        batches = range(0, len(windows), s.batch_windows)
        for b in progress_bar(batches, seconds=len(audio) / SAMPLE_RATE, enabled=progress):
            chunk = windows[b:b + s.batch_windows]
            L = max(w.length for w in chunk)
            batch = torch.zeros(len(chunk), L * hop)
            lengths = torch.tensor([w.length * hop for w in chunk])
            for i, w in enumerate(chunk):  # samples past the end stay zero (no padded copy of the audio)
                piece = audio[w.start * hop:w.stop * hop]
                batch[i, : len(piece)] = torch.from_numpy(piece)
            kw = {}
            if emo_t is not None:
                kw = {"emotion": torch.full((len(chunk),), emo_t, dtype=torch.long),
                      "intensity": torch.full((len(chunk),), inten_t)}
            y, _ = self.model.generate(batch.to(self.device), lengths.to(self.device), num_frames=L,
                                       steps=steps or s.steps, generator=gen, guidance_scale=guidance_scale,
                                       temperature=s.temperature if temperature is None else temperature,
                                       average=s.average if average is None else average, sampler=sampler, **kw)
            y = y.float().cpu().numpy()
            parts += [joiner.add(y[i, : w.length]) for i, w in enumerate(chunk)]
        values = np.concatenate(parts)
        if s.silence_gate:
            env = chunked_envelope(audio, frames)
            values = silence_gate(values, env, list(self.model.vae.regions.mouth), floor_db=s.silence_floor_db)
        # ARKit weights live in 0..1; the decoder is a regression head and can overshoot. The count
        # is kept on the result (and printed by the CLI) so nothing is hidden.
        clamped = int(np.count_nonzero((values < 0.0) | (values > 1.0)))
        values = np.clip(values, 0.0, 1.0)
        if fps != MODEL_FPS:
            values = resample_linear(values, MODEL_FPS, fps, max(1, int(round(len(audio) / SAMPLE_RATE * fps))))
        return Animation(values.astype(np.float32), float(fps), clamped=clamped)

    # For emodiffusion.evaluate: the Predictor protocol.
    name = "emodiffusion"

    def predict(self, audio: np.ndarray, frames: int, *, record=None, seed: int = 0,
                steps: int | None = None, temperature: float | None = None, average: int | None = None,
                emotion: str | None = None, intensity: float | None = None, sampler: str | None = None) -> np.ndarray:
        """[frames, 51] for 16 kHz ``audio``: the last frame held (or frames cut) to match."""
        y = self(audio, SAMPLE_RATE, seed=seed, steps=steps, temperature=temperature, average=average,
                 emotion=emotion, intensity=intensity, sampler=sampler).values
        if y.shape[0] < frames:
            y = np.concatenate([y, np.repeat(y[-1:], frames - y.shape[0], axis=0)])
        return y[:frames]
