"""The trained baselines by name: build, save, load, and wrap as an evaluation Predictor.

Checkpoints go through emodiffusion.checkpoint (safetensors + JSON sidecar) with kind
``baseline/<name>``; the sidecar's config is the baseline's config, checked key by key on load.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from emodiffusion.checkpoint import CheckpointError, load_module, read_sidecar, save_module
from emodiffusion.models.baselines.codetalker import CodeTalkerBaseline, CodeTalkerConfig
from emodiffusion.models.baselines.common import NUM_CHANNELS
from emodiffusion.models.baselines.facediffuser import FaceDiffuserBaseline, FaceDiffuserConfig
from emodiffusion.models.baselines.faceformer import FaceFormerBaseline, FaceFormerConfig
from emodiffusion.models.baselines.mdm import MDMBaseline, MDMConfig
from emodiffusion.models.config import ConfigError
from emodiffusion.windowing import join_windows, plan_windows

BASELINES: dict[str, tuple[type, type]] = {
    "faceformer": (FaceFormerConfig, FaceFormerBaseline),
    "mdm": (MDMConfig, MDMBaseline),
    "facediffuser": (FaceDiffuserConfig, FaceDiffuserBaseline),
    "codetalker": (CodeTalkerConfig, CodeTalkerBaseline),
}
KIND_PREFIX = "baseline/"


def _lookup(name: str) -> tuple[type, type]:
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; known: {', '.join(BASELINES)}")
    return BASELINES[name]


def config_from_json(name: str, data: dict, where: str | None = None):
    """A baseline's config from JSON (unknown keys refused, values validated)."""
    cfg_cls, _ = _lookup(name)
    return cfg_cls.from_json(data, where or name)


def build_baseline(name: str, cfg=None) -> nn.Module:
    cfg_cls, model_cls = _lookup(name)
    if cfg is not None and not isinstance(cfg, cfg_cls):
        raise TypeError(f"baseline {name!r} needs a {cfg_cls.__name__}, got {type(cfg).__name__}")
    return model_cls(cfg)


def save_baseline(path: str | Path, model: nn.Module, *, overwrite: bool = False, extra: dict | None = None) -> Path:
    """Weights + config of a trained baseline; returns the .safetensors path."""
    if getattr(model, "kind", None) not in BASELINES:
        raise TypeError(f"{type(model).__name__} is not one of the baselines ({', '.join(BASELINES)})")
    return save_module(path, model, kind=KIND_PREFIX + model.kind, config=model.cfg.to_json(), extra=extra,
                       overwrite=overwrite)


def load_baseline(path: str | Path, *, device: str | torch.device = "cpu") -> nn.Module:
    """The baseline stored at ``path`` (any of the four; the sidecar's kind says which)."""
    meta = read_sidecar(path)
    kind = meta.get("kind", "")
    if not isinstance(kind, str) or not kind.startswith(KIND_PREFIX) or kind[len(KIND_PREFIX):] not in BASELINES:
        raise CheckpointError(f"{path}: field 'kind' is {kind!r}; expected one of "
                              f"{', '.join(KIND_PREFIX + n for n in BASELINES)}")
    name = kind[len(KIND_PREFIX):]
    try:
        cfg = config_from_json(name, meta["config"], where=f"{path}: config")
    except ConfigError as exc:
        raise CheckpointError(str(exc)) from None
    model = build_baseline(name, cfg)
    load_module(path, model, kind=kind)
    return model.to(device).eval()


class BaselinePredictor:
    """``predict(audio, frames, *, record, seed) -> [frames, 51]`` (emodiffusion.evaluate's protocol).

    The whole clip goes through the model in one pass unless ``window`` is set; then long audio is
    cut into overlapping windows joined by emodiffusion.windowing's crossfade (the models have no
    length cap, but an autoregressive roll-out costs O(T^2) per frame).
    """

    def __init__(self, model: nn.Module, *, name: str | None = None, steps: int | None = None,
                 window: int | None = None, overlap: int = 25, device: str | torch.device = "cpu"):
        if window is not None:
            plan_windows(window, window, overlap)  # validates window / overlap now, not mid-evaluation
        self.model = model.to(device).eval()
        self.name = name or model.kind
        self.steps, self.window, self.overlap = steps, window, overlap
        self.device = torch.device(device)
        enc = model.audio_encoder
        spf = enc.sample_rate / enc.fps
        if abs(spf - round(spf)) > 1e-9:
            raise ValueError(f"{enc.sample_rate} Hz is not a whole number of samples per frame at {enc.fps} fps")
        self.samples_per_frame = int(round(spf))

    def _run(self, audio: np.ndarray, frames: int, generator: torch.Generator) -> np.ndarray:
        x = torch.from_numpy(np.ascontiguousarray(audio, dtype=np.float32))[None].to(self.device)
        out, mask = self.model.generate(x, num_frames=frames, steps=self.steps, generator=generator)
        if int(mask.sum()) != frames:
            raise RuntimeError(f"{self.name}: the audio front end gave {int(mask.sum())} frames, expected {frames}")
        return out[0].float().cpu().numpy()

    def predict(self, audio: np.ndarray, frames: int, *, record=None, seed: int = 0) -> np.ndarray:
        audio = np.asarray(audio, dtype=np.float32)
        if audio.ndim != 1:
            raise ValueError(f"{self.name}: expected mono audio [samples] at 16 kHz, got shape {audio.shape}")
        if frames < 1:
            raise ValueError(f"{self.name}: nothing to animate ({frames} frames)")
        need = frames * self.samples_per_frame  # the corpus's audio may end up to a frame early
        audio = np.pad(audio, (0, max(0, need - audio.shape[0])))[:need]
        device = self.device if self.device.type == "cuda" else "cpu"
        generator = torch.Generator(device=device).manual_seed(int(seed))
        if self.window is None:
            return self._run(audio, frames, generator)
        windows = plan_windows(frames, self.window, self.overlap)
        spf = self.samples_per_frame
        outputs = [self._run(audio[w.start * spf:w.stop * spf], w.length, generator) for w in windows]
        result = join_windows(windows, outputs, frames)
        assert result.shape == (frames, NUM_CHANNELS)
        return result
