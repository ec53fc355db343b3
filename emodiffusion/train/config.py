"""The training run's settings: the model, the data, and one block per stage.

A config file is JSON with any subset of {"model": ..., "data": ..., "train": ...}; missing keys
take the defaults below, unknown keys are errors naming the path. Command-line overrides are
``dotted.key=value`` (the value parsed as JSON when it can be, else taken as a string), e.g.
``train.vae.epochs=2 data.corpus=/data/mycorpus model.vae.vae.latent_dim=128``.
"""

from __future__ import annotations

import copy
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from emodiffusion.audio.augment import AugmentConfig
from emodiffusion.jsonconfig import ConfigError, from_dict
from emodiffusion.models.config import ModelConfig
from emodiffusion.timing import WINDOW_FRAMES

STAGES = ("vae", "adapter", "denoiser")


@dataclass
class DataConfig:
    corpus: str = ""                 # a corpus folder (emodiffusion.data.corpus)
    train_split: str = "train"
    val_split: str = "val"           # skipped when the corpus has no clip in it
    max_frames: int = WINDOW_FRAMES  # random crops of at most this many frames (saved with the model)
    cache_dir: str | None = None     # frozen audio features (wav2vec2), phone tracks; default <out_dir>/feature-cache


@dataclass
class StageConfig:
    epochs: int = 10
    batch_size: int = 32
    lr: float = 1e-4
    weight_decay: float = 0.0
    warmup_steps: int = 0
    grad_clip: float = 1.0           # max gradient norm; 0 = off
    max_steps: int | None = None     # stop early (after this many optimizer steps in the stage)
    # denoiser stage only (eq. 6): L_upper = lambda_lat L_lat + lambda_apt L_apt
    lambda_lat: float = 1.0
    lambda_apt: float = 10.0
    apt_weighting: str = "uniform"     # "uniform" (eq. 5 as written) or "alpha_bar" (see models.adapter)
    # beyond the paper: + lambda_rec * (reconstruction of the motion decoded from the z_0 estimate),
    # for every region's denoiser (docs/model.md, "Decoded-motion loss"); 0 = the paper's losses
    lambda_rec: float = 0.0
    # beyond the paper: + lambda_audio_motion * (each frame's blendshapes regressed from the audio
    # embedding by a linear head used only in training; docs/model.md, "Audio-motion loss")
    lambda_audio_motion: float = 0.0
    # beyond the paper (issue 12): with model.vae.mouth_decoder_audio, + lambda_mouth_decoder * (the
    # mouth decoded, audio-aware decoder trained, from the mouth denoiser's z_0 estimate)
    lambda_mouth_decoder: float = 0.0

    def validate(self, where: str) -> None:
        for name in ("epochs", "batch_size"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"{where}.{name}: must be an int >= 1, got {v!r}")
        if self.lr <= 0:
            raise ConfigError(f"{where}.lr: must be > 0, got {self.lr!r}")
        if self.max_steps is not None and (not isinstance(self.max_steps, int) or self.max_steps < 1):
            raise ConfigError(f"{where}.max_steps: must be null or an int >= 1, got {self.max_steps!r}")
        if self.apt_weighting not in ("uniform", "alpha_bar"):
            raise ConfigError(f"{where}.apt_weighting: must be 'uniform' or 'alpha_bar', got {self.apt_weighting!r}")
        for name in ("lambda_lat", "lambda_apt", "lambda_rec", "lambda_audio_motion", "lambda_mouth_decoder"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{where}.{name}: must be >= 0, got {getattr(self, name)!r}")


@dataclass
class TrainConfig:
    out_dir: str = "runs/emodiffusion"
    seed: int = 0
    device: str = "auto"             # "auto" (CUDA when present), "cpu", "cuda", "cuda:1", ...
    amp: str = "none"                # "none", "bf16" (GPU, or CPUs with AMX), "fp16" (GPU only)
    threads: int | None = None       # torch CPU threads (None: torch's default)
    ema_decay: float = 0.999         # 0 = no EMA; the final weights written are the EMA ones
    log_every: int = 10              # steps between CSV / TensorBoard rows
    checkpoint_every: int = 200      # steps between resumable checkpoints (also at each epoch end)
    val_every: int = 1               # epochs between validation passes; 0 = never
    vae: StageConfig = field(default_factory=lambda: StageConfig(epochs=1000))
    adapter: StageConfig = field(default_factory=lambda: StageConfig(epochs=100))
    denoiser: StageConfig = field(default_factory=lambda: StageConfig(epochs=2000))
    augment: AugmentConfig = field(default_factory=AugmentConfig)

    def validate(self, where: str = "train") -> None:
        if self.amp not in ("none", "bf16", "fp16"):
            raise ConfigError(f"{where}.amp: must be 'none', 'bf16' or 'fp16', got {self.amp!r}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ConfigError(f"{where}.ema_decay: must be in [0, 1), got {self.ema_decay!r}")
        for name in ("log_every", "checkpoint_every"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ConfigError(f"{where}.{name}: must be an int >= 1")
        for stage in STAGES:
            getattr(self, stage).validate(f"{where}.{stage}")
        self.augment.validate(f"{where}.augment")


@dataclass
class RunConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def validate(self) -> "RunConfig":
        self.model.validate()
        self.train.validate()
        reads, weight = self.model.vae.mouth_decoder_audio, self.train.denoiser.lambda_mouth_decoder
        if reads and weight <= 0:
            raise ConfigError("model.vae.mouth_decoder_audio is true, so train.denoiser.lambda_mouth_decoder must be "
                              "> 0 (the loss that teaches the mouth decoder to read the audio)")
        if weight > 0 and not reads:
            raise ConfigError(f"train.denoiser.lambda_mouth_decoder is {weight!r} but model.vae.mouth_decoder_audio "
                              "is false: no mouth decoder reads the audio")
        return self

    def to_json(self) -> dict:
        return asdict(self)


def parse_override(text: str) -> tuple[list[str], object]:
    if "=" not in text:
        raise ConfigError(f"override {text!r}: expected dotted.key=value")
    key, raw = text.split("=", 1)
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key.strip().split("."), value


def apply_override(data: dict, keys: list[str], value, *, defaults: dict) -> None:
    """Set data[k1][k2]... = value, checking each key exists in the defaults' structure."""
    node, ref = data, defaults
    for i, k in enumerate(keys):
        if not isinstance(ref, dict) or k not in ref:
            path = ".".join(keys[: i + 1])
            raise ConfigError(f"override {'.'.join(keys)}: unknown key {path!r}")
        if i == len(keys) - 1:
            node[k] = value
        else:
            node = node.setdefault(k, {})
            ref = ref[k]


def merge(base: dict, update: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in update.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_run_config(path: str | Path | None, overrides: list[str] = ()) -> RunConfig:
    """Defaults <- the JSON file <- the overrides, validated."""
    defaults = RunConfig().to_json()
    data: dict = {}
    if path is not None:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise ConfigError(f"{path}: no such config file") from None
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path}: not valid JSON ({exc})") from None
        data.pop("comment", None)  # a free-text note at the top level is allowed
    for text in overrides:
        keys, value = parse_override(text)
        apply_override(data, keys, value, defaults=defaults)
    where = str(path) if path is not None else "config"
    return from_dict(RunConfig, merge(defaults, data), where).validate()
