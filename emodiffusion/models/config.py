"""Every model setting in one place: a dataclass per component, all round-tripping through JSON.

``ModelConfig`` holds the whole model (audio encoder, dual VAE, denoisers, emotion adapter,
diffusion schedule). ``ModelConfig.from_json`` refuses unknown keys and names the bad field, so a
typo in a config file is an error rather than a silently ignored setting.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field, fields
from typing import Any, TypeVar

from emodiffusion.blendshapes import UPPER_FACE_NAMES, canonical
from emodiffusion.emotions import NUM_EMOTIONS


class ConfigError(ValueError):
    """A config value or key that is not what the model expects."""


T = TypeVar("T")


def from_dict(cls: type[T], data: Any, where: str) -> T:
    """Build dataclass ``cls`` from ``data``; nested dataclass fields are built recursively."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a JSON object, got {type(data).__name__}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(known)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in data.items():
        sub = hints.get(name)
        nested = isinstance(sub, type) and dataclasses.is_dataclass(sub)
        kwargs[name] = from_dict(sub, value, f"{where}.{name}") if nested else value
    try:
        obj = cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return obj


def _check(cond: bool, where: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{where}: {msg}")


class _JsonMixin:
    def to_json(self) -> dict:
        return dataclasses.asdict(self)  # type: ignore[arg-type]

    @classmethod
    def from_json(cls, data: dict, where: str | None = None):
        return from_dict(cls, data, where or cls.__name__)


@dataclass
class TransformerConfig(_JsonMixin):
    """A skip transformer stack (the paper: 9 layers, 4 heads, d = 256)."""

    layers: int = 9
    heads: int = 4
    ff_dim: int = 1024
    dropout: float = 0.1
    activation: str = "gelu"

    def validate(self, d_model: int, where: str) -> None:
        _check(isinstance(self.layers, int) and self.layers >= 1, f"{where}.layers", f"must be an int >= 1, got {self.layers!r}")
        _check(isinstance(self.heads, int) and self.heads >= 1 and d_model % self.heads == 0, f"{where}.heads",
               f"must divide the model width {d_model}, got {self.heads!r}")
        _check(self.ff_dim >= 1, f"{where}.ff_dim", f"must be >= 1, got {self.ff_dim!r}")
        _check(0.0 <= self.dropout < 1.0, f"{where}.dropout", f"must be in [0, 1), got {self.dropout!r}")
        _check(self.activation in ("gelu", "relu"), f"{where}.activation", f"must be 'gelu' or 'relu', got {self.activation!r}")


@dataclass
class VAEConfig(_JsonMixin):
    """One motion VAE (the channel count comes from the region it models)."""

    latent_tokens: int = 1       # n of z in R^{n x d}; the paper's ablation tries 1, 3, 5
    latent_dim: int = 256        # d
    transformer: TransformerConfig = field(default_factory=TransformerConfig)
    kl_weight: float = 1e-4
    rec_weight: float = 1.0
    rec_loss: str = "mse"        # "mse" (the paper) or "smooth_l1" (what MLD uses)
    # Decoder memory: 0 = z itself (the paper). M > 0 = each z token unpacked by one linear map into
    # M memory tokens, so that the cross-attention can give different frames different mixtures of
    # z (with one memory token, softmax attention hands every frame the same vector). See docs/model.md.
    memory_tokens: int = 0
    # Standardise each channel with the training set's mean and std (floored at std_floor) before
    # the encoder, undo it after the decoder, and measure the reconstruction loss in standardised
    # units. Raw ARKit values are small (most channels move by a few hundredths), so without it the
    # sinusoidal positions swamp the motion in the encoder's input and the VAE learns only the mean
    # face (measured: docs/model.md).
    normalize: bool = True
    std_floor: float = 0.02

    def validate(self, where: str = "vae") -> None:
        _check(isinstance(self.latent_tokens, int) and self.latent_tokens >= 1, f"{where}.latent_tokens", "must be an int >= 1")
        _check(isinstance(self.latent_dim, int) and self.latent_dim >= 1, f"{where}.latent_dim", "must be an int >= 1")
        _check(self.kl_weight >= 0 and self.rec_weight >= 0, where, "loss weights must be >= 0")
        _check(self.std_floor > 0, f"{where}.std_floor", "must be > 0")
        _check(isinstance(self.memory_tokens, int) and self.memory_tokens >= 0, f"{where}.memory_tokens",
               "must be an int >= 0")
        _check(self.rec_loss in ("mse", "smooth_l1"), f"{where}.rec_loss", f"must be 'mse' or 'smooth_l1', got {self.rec_loss!r}")
        self.transformer.validate(self.latent_dim, f"{where}.transformer")


@dataclass
class DualVAEConfig(_JsonMixin):
    """Two VAEs (upper face, mouth) or, for the ablation, one over all 51 channels."""

    mode: str = "dual"                                        # "dual" or "single"
    upper_names: list = field(default_factory=lambda: list(UPPER_FACE_NAMES))
    vae: VAEConfig = field(default_factory=VAEConfig)

    def validate(self, where: str = "dual_vae") -> None:
        _check(self.mode in ("dual", "single"), f"{where}.mode", f"must be 'dual' or 'single', got {self.mode!r}")
        for i, name in enumerate(self.upper_names):
            try:
                canonical(name)
            except ValueError as exc:
                raise ConfigError(f"{where}.upper_names[{i}]: {exc}") from None
        self.vae.validate(f"{where}.vae")


@dataclass
class AudioEncoderConfig(_JsonMixin):
    """tau_theta: ``mel`` (trainable, no weights) or ``wav2vec2`` (frozen local model + projection)."""

    kind: str = "mel"
    out_dim: int = 256
    fps: float = 25.0
    sample_rate: int = 16000
    # mel
    n_mels: int = 80
    n_fft: int = 512
    win_length: int = 400       # 25 ms
    sub_frames: int = 4         # log-mel frames stacked per animation frame (100 Hz at 25 fps)
    conv_kernel: int = 5
    transformer: TransformerConfig = field(default_factory=lambda: TransformerConfig(layers=2, ff_dim=512, dropout=0.0))
    # wav2vec2
    model_dir: str | None = None   # a local Hugging Face folder; never downloaded
    layer: int | None = None       # hidden_states index; None = last_hidden_state

    def validate(self, where: str = "audio") -> None:
        _check(self.kind in ("mel", "wav2vec2"), f"{where}.kind", f"must be 'mel' or 'wav2vec2', got {self.kind!r}")
        _check(self.fps > 0 and self.sample_rate > 0, where, "fps and sample_rate must be > 0")
        _check(self.sub_frames >= 1 and self.n_mels >= 1, where, "sub_frames and n_mels must be >= 1")
        _check(self.win_length <= self.n_fft, f"{where}.win_length", f"must be <= n_fft ({self.n_fft})")
        _check(self.conv_kernel % 2 == 1, f"{where}.conv_kernel", "must be odd (centred convolution)")
        if self.kind == "wav2vec2":
            _check(bool(self.model_dir), f"{where}.model_dir", "the wav2vec2 encoder needs a local model folder")
        if self.transformer.layers > 0:
            self.transformer.validate(self.out_dim, f"{where}.transformer")


@dataclass
class DenoiserConfig(_JsonMixin):
    """epsilon_theta for one region's latent."""

    transformer: TransformerConfig = field(default_factory=TransformerConfig)
    fusion: str = "concat"              # "concat" (the paper's choice) or "cross" (cross-attention)
    emotion_conditioning: bool = False  # audio-only is the paper's default
    cond_drop_prob: float = 0.1         # classifier-free guidance: emotion dropped in training
    # concat only. "joint": every token attends to every token (the shipped checkpoint);
    # "audio_only": audio tokens attend to audio only, so their keys and values are computed once
    # per window and each sampling step runs the few z / timestep tokens (models/audio_cache.py).
    audio_attention: str = "joint"

    def validate(self, d_model: int, where: str = "denoiser") -> None:
        _check(self.fusion in ("concat", "cross"), f"{where}.fusion", f"must be 'concat' or 'cross', got {self.fusion!r}")
        _check(self.audio_attention in ("joint", "audio_only"), f"{where}.audio_attention",
               f"must be 'joint' or 'audio_only', got {self.audio_attention!r}")
        _check(self.audio_attention == "joint" or self.fusion == "concat", f"{where}.audio_attention",
               "'audio_only' applies to fusion 'concat' (with 'cross' the audio never attends to z)")
        _check(0.0 <= self.cond_drop_prob <= 1.0, f"{where}.cond_drop_prob", "must be in [0, 1]")
        self.transformer.validate(d_model, f"{where}.transformer")


@dataclass
class AdapterConfig(_JsonMixin):
    """F_apt: a transformer-encoder emotion classifier of upper-face motion."""

    d_model: int = 256
    transformer: TransformerConfig = field(default_factory=lambda: TransformerConfig(layers=4, heads=4))
    num_classes: int = NUM_EMOTIONS

    def validate(self, where: str = "adapter") -> None:
        _check(self.num_classes == NUM_EMOTIONS, f"{where}.num_classes", f"must be {NUM_EMOTIONS} (emodiffusion.emotions)")
        self.transformer.validate(self.d_model, f"{where}.transformer")


@dataclass
class DiffusionConfig(_JsonMixin):
    """DDPM training schedule and DDIM sampling (the paper: 1000 steps, betas 8.5e-4 .. 0.012, 50 at test)."""

    train_steps: int = 1000
    beta_start: float = 8.5e-4
    beta_end: float = 0.012
    schedule: str = "scaled_linear"   # "linear" (the paper's text) or "scaled_linear" (MLD / diffusers)
    sample_steps: int = 50
    eta: float = 0.0
    guidance_scale: float = 1.0       # classifier-free guidance on the emotion condition (1 = off)
    clip_z0: float = 0.0              # DDIM: clamp z_0 estimates to [-c, c] (normalised latents); 0 = off
    # What the denoiser outputs: "epsilon" (the paper, MLD) or "sample" (z_0 itself, MDM's choice).
    # L_lat is the MSE of that output against its target. See docs/model.md for why it matters.
    prediction: str = "epsilon"

    def validate(self, where: str = "diffusion") -> None:
        _check(self.prediction in ("epsilon", "sample"), f"{where}.prediction",
               f"must be 'epsilon' or 'sample', got {self.prediction!r}")
        _check(self.schedule in ("linear", "scaled_linear"), f"{where}.schedule", f"must be 'linear' or 'scaled_linear', got {self.schedule!r}")
        _check(isinstance(self.train_steps, int) and self.train_steps >= 2, f"{where}.train_steps", "must be an int >= 2")
        _check(0 < self.beta_start < self.beta_end < 1, where, "need 0 < beta_start < beta_end < 1")
        _check(isinstance(self.sample_steps, int) and 1 <= self.sample_steps <= self.train_steps, f"{where}.sample_steps",
               f"must be an int in [1, train_steps={self.train_steps}]")
        _check(self.eta >= 0, f"{where}.eta", "must be >= 0")
        _check(self.clip_z0 >= 0, f"{where}.clip_z0", "must be >= 0 (0 = off)")


@dataclass
class ModelConfig(_JsonMixin):
    """The whole EmoDiffusion model."""

    audio: AudioEncoderConfig = field(default_factory=AudioEncoderConfig)
    vae: DualVAEConfig = field(default_factory=DualVAEConfig)
    denoiser: DenoiserConfig = field(default_factory=DenoiserConfig)
    adapter: AdapterConfig = field(default_factory=AdapterConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)

    def validate(self) -> "ModelConfig":
        self.audio.validate("model.audio")
        self.vae.validate("model.vae")
        self.denoiser.validate(self.vae.vae.latent_dim, "model.denoiser")
        self.adapter.validate("model.adapter")
        self.diffusion.validate("model.diffusion")
        return self

