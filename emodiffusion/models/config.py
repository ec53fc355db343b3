"""Every model setting in one place: a dataclass per component, all round-tripping through JSON.

``ModelConfig`` holds the whole model (audio encoder, dual VAE, denoisers, emotion adapter,
diffusion schedule). ``ModelConfig.from_json`` refuses unknown keys and names the bad field, so a
typo in a config file is an error rather than a silently ignored setting.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from emodiffusion.blendshapes import UPPER_FACE_NAMES, canonical
from emodiffusion.emotions import NUM_EMOTIONS
from emodiffusion.jsonconfig import ConfigError, JsonMixin, check, from_dict  # noqa: F401 (re-exported)
from emodiffusion.schedulers import DiffusionConfig
from emodiffusion.timing import FPS, SAMPLE_RATE


@dataclass
class TransformerConfig(JsonMixin):
    """A skip transformer stack (the paper: 9 layers, 4 heads, d = 256)."""

    layers: int = 9
    heads: int = 4
    ff_dim: int = 1024
    dropout: float = 0.1
    activation: str = "gelu"

    def validate(self, d_model: int, where: str) -> None:
        check(isinstance(self.layers, int) and self.layers >= 1, f"{where}.layers", f"must be an int >= 1, got {self.layers!r}")
        check(isinstance(self.heads, int) and self.heads >= 1 and d_model % self.heads == 0, f"{where}.heads",
               f"must divide the model width {d_model}, got {self.heads!r}")
        check(self.ff_dim >= 1, f"{where}.ff_dim", f"must be >= 1, got {self.ff_dim!r}")
        check(0.0 <= self.dropout < 1.0, f"{where}.dropout", f"must be in [0, 1), got {self.dropout!r}")
        check(self.activation in ("gelu", "relu"), f"{where}.activation", f"must be 'gelu' or 'relu', got {self.activation!r}")


@dataclass
class VAEConfig(JsonMixin):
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
        check(isinstance(self.latent_tokens, int) and self.latent_tokens >= 1, f"{where}.latent_tokens", "must be an int >= 1")
        check(isinstance(self.latent_dim, int) and self.latent_dim >= 1, f"{where}.latent_dim", "must be an int >= 1")
        check(self.kl_weight >= 0 and self.rec_weight >= 0, where, "loss weights must be >= 0")
        check(self.std_floor > 0, f"{where}.std_floor", "must be > 0")
        check(isinstance(self.memory_tokens, int) and self.memory_tokens >= 0, f"{where}.memory_tokens",
               "must be an int >= 0")
        check(self.rec_loss in ("mse", "smooth_l1"), f"{where}.rec_loss", f"must be 'mse' or 'smooth_l1', got {self.rec_loss!r}")
        self.transformer.validate(self.latent_dim, f"{where}.transformer")


@dataclass
class DualVAEConfig(JsonMixin):
    """Two VAEs (upper face, mouth) or, for the ablation, one over all 51 channels."""

    mode: str = "dual"                                        # "dual" or "single"
    upper_names: list = field(default_factory=lambda: list(UPPER_FACE_NAMES))
    vae: VAEConfig = field(default_factory=VAEConfig)
    # beyond the paper (issue 12): the mouth decoder also reads each frame's audio embedding and is
    # trained in the denoiser stage on the denoiser's own z_0 estimates (docs/model.md)
    mouth_decoder_audio: bool = False

    def validate(self, where: str = "dual_vae") -> None:
        check(self.mode in ("dual", "single"), f"{where}.mode", f"must be 'dual' or 'single', got {self.mode!r}")
        check(isinstance(self.mouth_decoder_audio, bool), f"{where}.mouth_decoder_audio", "must be true or false")
        check(not (self.mouth_decoder_audio and self.mode == "single"), f"{where}.mouth_decoder_audio",
              "needs mode 'dual' (there is no mouth part in the single VAE)")
        for i, name in enumerate(self.upper_names):
            try:
                canonical(name)
            except ValueError as exc:
                raise ConfigError(f"{where}.upper_names[{i}]: {exc}") from None
        self.vae.validate(f"{where}.vae")


MEL_NORMS = ("fixed", "window_mean", "window_mean_std")


@dataclass
class AudioEncoderConfig(JsonMixin):
    """tau_theta: ``mel`` (trainable, no weights) or ``wav2vec2`` (frozen local model + projection)."""

    kind: str = "mel"
    out_dim: int = 256
    fps: float = float(FPS)
    sample_rate: int = SAMPLE_RATE
    # mel
    n_mels: int = 80
    n_fft: int = 512
    win_length: int = 400       # 25 ms
    sub_frames: int = 4         # log-mel frames stacked per animation frame (100 Hz at 25 fps)
    conv_kernel: int = 5
    # "fixed": log-mel through one fixed affine map (every shipped model); "window_mean": each
    # window's per-band mean over its valid frames removed too, so a voice's or microphone's
    # average spectrum (what differs most between synthetic and human voices) no longer reaches
    # the model; "window_mean_std" also divides by each band's spread over the window.
    mel_norm: str = "fixed"
    # True: pocketsphinx's phone posteriors per frame (emodiffusion.audio.phones) join the log-mel
    # features: a recogniser trained on human voices tells the mouth which sound it hears.
    phones: bool = False
    # with phones: the share of training clips whose log-mel features are zeroed, so the phones
    # alone must place the mouth (the recogniser hears human voices better than synthetic ones)
    mel_dropout: float = 0.0
    transformer: TransformerConfig = field(default_factory=lambda: TransformerConfig(layers=2, ff_dim=512, dropout=0.0))
    # wav2vec2
    model_dir: str | None = None   # a local Hugging Face folder; never downloaded
    layer: int | None = None       # hidden_states index; None = last_hidden_state

    def validate(self, where: str = "audio") -> None:
        check(self.kind in ("mel", "wav2vec2"), f"{where}.kind", f"must be 'mel' or 'wav2vec2', got {self.kind!r}")
        check(self.fps > 0 and self.sample_rate > 0, where, "fps and sample_rate must be > 0")
        check(self.sub_frames >= 1 and self.n_mels >= 1, where, "sub_frames and n_mels must be >= 1")
        check(self.win_length <= self.n_fft, f"{where}.win_length", f"must be <= n_fft ({self.n_fft})")
        check(self.conv_kernel % 2 == 1, f"{where}.conv_kernel", "must be odd (centred convolution)")
        check(self.mel_norm in MEL_NORMS, f"{where}.mel_norm", f"must be one of {', '.join(MEL_NORMS)}, got {self.mel_norm!r}")
        check(self.kind == "mel" or self.mel_norm == "fixed", f"{where}.mel_norm", "applies to kind 'mel' only")
        check(isinstance(self.phones, bool), f"{where}.phones", f"must be true or false, got {self.phones!r}")
        check(self.kind == "mel" or not self.phones, f"{where}.phones", "applies to kind 'mel' only")
        check(not self.phones or self.sample_rate == 16000, f"{where}.phones",
              f"the phone recogniser hears 16000 Hz audio, but sample_rate is {self.sample_rate}")
        check(isinstance(self.mel_dropout, (int, float)) and 0.0 <= self.mel_dropout < 1.0, f"{where}.mel_dropout",
              f"must be in [0, 1), got {self.mel_dropout!r}")
        check(self.mel_dropout == 0.0 or self.phones, f"{where}.mel_dropout", "needs phones: true (else nothing is left to hear)")
        if self.kind == "wav2vec2":
            check(bool(self.model_dir), f"{where}.model_dir", "the wav2vec2 encoder needs a local model folder")
        if self.transformer.layers > 0:
            self.transformer.validate(self.out_dim, f"{where}.transformer")


@dataclass
class DenoiserConfig(JsonMixin):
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
        check(self.fusion in ("concat", "cross"), f"{where}.fusion", f"must be 'concat' or 'cross', got {self.fusion!r}")
        check(self.audio_attention in ("joint", "audio_only"), f"{where}.audio_attention",
              f"must be 'joint' or 'audio_only', got {self.audio_attention!r}")
        check(self.audio_attention == "joint" or self.fusion == "concat", f"{where}.audio_attention",
              "'audio_only' applies to fusion 'concat' (with 'cross' the audio never attends to z)")
        check(0.0 <= self.cond_drop_prob <= 1.0, f"{where}.cond_drop_prob", "must be in [0, 1]")
        self.transformer.validate(d_model, f"{where}.transformer")


@dataclass
class AdapterConfig(JsonMixin):
    """F_apt: a transformer-encoder emotion classifier of upper-face motion."""

    d_model: int = 256
    transformer: TransformerConfig = field(default_factory=lambda: TransformerConfig(layers=4, heads=4))
    num_classes: int = NUM_EMOTIONS

    def validate(self, where: str = "adapter") -> None:
        check(self.num_classes == NUM_EMOTIONS, f"{where}.num_classes", f"must be {NUM_EMOTIONS} (emodiffusion.emotions)")
        self.transformer.validate(self.d_model, f"{where}.transformer")


@dataclass
class ModelConfig(JsonMixin):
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

