"""tau_theta: audio [B, S] at 16 kHz -> one embedding per animation frame [B, T, d].

Two encoders behind one interface (``AudioEncoder``):

- ``MelAudioEncoder`` (the default): log-mel frames stacked per animation frame, then a
  trainable Linear + masked 1-D convolutions + a small skip transformer. No pretrained weights.
- ``Wav2Vec2AudioEncoder``: a frozen Hugging Face Wav2Vec2 / HuBERT / WavLM model from a LOCAL
  folder (never downloaded), its 50 Hz features aligned to the fps grid, then a trainable Linear.

Each splits into ``encode_frozen`` (no trainable weights: cacheable per clip on disk, see
emodiffusion.data.dataset.FeatureCache) and ``project`` (the trainable part). Padding never
changes a clip's valid frames: a clip gives the same embeddings alone or padded in a batch.

The features themselves (log-mel, alignment to the fps grid, the loudness envelope) are in
emodiffusion/audio/features.py.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from emodiffusion.audio.features import LogMel, align_to_frames, frames_for_samples, is_integer_ratio, stack_subframes
from emodiffusion.audio.phones import PHONES, RECOGNISER, batch_posteriors, phone_posteriors
from emodiffusion.models.config import AudioEncoderConfig
from emodiffusion.models.layers import SinusoidalPositionalEncoding, SkipTransformerEncoder, lengths_to_mask, normalize_window
from emodiffusion.timing import samples_per_frame


# -- encoders ------------------------------------------------------------------------------------
class AudioEncoder(nn.Module):
    """The common interface. Subclasses set ``frozen_dim`` and implement the two halves."""

    frozen_dim: int

    def __init__(self, cfg: AudioEncoderConfig):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        self.sample_rate, self.fps, self.out_dim = cfg.sample_rate, cfg.fps, cfg.out_dim
        self.samples_per_frame = samples_per_frame(cfg.sample_rate, cfg.fps)  # audio samples per output frame

    def num_frames(self, num_samples: int) -> int:
        return frames_for_samples(num_samples, self.sample_rate, self.fps)

    def _frame_layout(self, audio: torch.Tensor, lengths: torch.Tensor | None, num_frames: int | None):
        """(samples per clip [B], frames per clip [B], T, valid-mask [B, T]) for audio [B, S]."""
        if audio.ndim != 2:
            raise ValueError(f"audio must be [batch, samples] at {self.sample_rate} Hz, got {list(audio.shape)}")
        B, S = audio.shape
        if lengths is None:
            lengths = torch.full((B,), S, dtype=torch.long)
        lengths = lengths.to("cpu").long()
        if int(lengths.max()) > S or int(lengths.min()) <= 0:
            raise ValueError(f"audio lengths must be in 1..{S} samples, got {lengths.tolist()}")
        frames = torch.tensor([max(1, self.num_frames(int(n))) for n in lengths])
        T = int(frames.max()) if num_frames is None else int(num_frames)
        frames = frames.clamp(max=T)
        return lengths, frames, T, lengths_to_mask(frames, T).to(audio.device)

    def encode_frozen(self, audio: torch.Tensor, lengths: torch.Tensor | None = None, num_frames: int | None = None,
                      phones: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """audio [B, S] (+ valid samples per clip) -> (features [B, T, frozen_dim], valid-mask [B, T])."""
        raise NotImplementedError

    def project(self, features: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """The trainable part: features [B, T, frozen_dim] -> embeddings [B, T, out_dim] (0 where padded)."""
        raise NotImplementedError

    def forward(self, audio: torch.Tensor, lengths: torch.Tensor | None = None, num_frames: int | None = None,
                phones: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        features, mask = self.encode_frozen(audio, lengths, num_frames, phones)
        return self.project(features, mask), mask

    def clip_phones(self, audio: np.ndarray, frames: int) -> np.ndarray | None:
        """With ``phones``, a whole clip's posteriors [frames, 40], decoded once as training saw them
        (callers cut each window's frames and pass them as ``phones``); None otherwise."""
        return phone_posteriors(audio, frames, self.fps) if self.cfg.phones else None

    @property
    def feature_key(self) -> str:
        """Identifies what ``encode_frozen`` computes (for the on-disk feature cache)."""
        raise NotImplementedError

    def feature_fn(self):
        """A function for ClipDataset(feature_fn=...): 16 kHz mono samples -> [frames, frozen_dim]."""
        def compute(samples: np.ndarray) -> np.ndarray:
            audio = torch.from_numpy(np.asarray(samples, dtype=np.float32))[None]
            with torch.no_grad():
                feats, _ = self.encode_frozen(audio.to(self._device()))
            return feats[0].float().cpu().numpy()
        return compute

    def _device(self) -> torch.device:
        for p in self.parameters():
            return p.device
        return torch.device("cpu")


class MelAudioEncoder(AudioEncoder):
    """Log-mel (sub_frames per animation frame, stacked) -> Linear -> 2 masked convs -> transformer."""

    def __init__(self, cfg: AudioEncoderConfig):
        super().__init__(cfg)
        sub_rate = cfg.fps * cfg.sub_frames
        hop = cfg.sample_rate / sub_rate
        # An exact hop keeps sub-frames on the grid; otherwise a 10 ms hop is interpolated.
        self.exact_hop = is_integer_ratio(cfg.sample_rate, sub_rate)
        self.logmel = LogMel(cfg.sample_rate, cfg.n_fft, cfg.win_length, int(round(hop)) if self.exact_hop else cfg.sample_rate // 100,
                             cfg.n_mels)
        self.frozen_dim = cfg.sub_frames * cfg.n_mels + (len(PHONES) if cfg.phones else 0)  # phones last
        d = cfg.out_dim
        self.input_proj = nn.Linear(self.frozen_dim, d)
        pad = cfg.conv_kernel // 2
        self.convs = nn.ModuleList(nn.Conv1d(d, d, cfg.conv_kernel, padding=pad) for _ in range(2))
        self.pos = SinusoidalPositionalEncoding(d)
        self.transformer = SkipTransformerEncoder(d, cfg.transformer) if cfg.transformer.layers > 0 else None

    def batch_phones(self, audio: torch.Tensor, lengths: torch.Tensor | None = None,
                     num_frames: int | None = None) -> torch.Tensor:
        """Phone posteriors [B, T, 40] of each clip's valid samples alone, as the training cache decoded them."""
        lengths, frames, T, _ = self._frame_layout(audio, lengths, num_frames)
        return batch_posteriors(audio, lengths, frames, T, self.fps)

    @property
    def feature_key(self) -> str:
        c = self.cfg
        norm = "" if c.mel_norm == "fixed" else f"|norm={c.mel_norm}"  # the shipped keys unchanged
        norm += f"|phones={RECOGNISER}" if c.phones else ""
        return f"logmel|sr={c.sample_rate}|fps={c.fps}|sub={c.sub_frames}|mels={c.n_mels}|fft={c.n_fft}|win={c.win_length}{norm}"

    def encode_frozen(self, audio, lengths=None, num_frames=None, phones=None):
        """``phones`` [B, T, len(PHONES)]: precomputed posteriors (a training cache); else decoded here."""
        lengths, frames, T, mask = self._frame_layout(audio, lengths, num_frames)
        sub = self.cfg.sub_frames
        # zero everything past each clip's end so padding cannot leak into the last frames
        sample_mask = torch.arange(audio.shape[1], device=audio.device)[None] < lengths.to(audio.device)[:, None]
        logmel = self.logmel(audio * sample_mask)
        if not self.exact_hop:
            logmel = align_to_frames(logmel, self.sample_rate / self.logmel.hop_length, self.fps * sub, T * sub)
        feats = normalize_window(stack_subframes(logmel, sub, T) * mask.unsqueeze(-1).to(logmel.dtype), mask, sub,
                                 self.cfg.mel_norm)
        if self.cfg.phones:
            phones = self.batch_phones(audio, lengths, num_frames) if phones is None else phones
            if tuple(phones.shape) != (audio.shape[0], T, len(PHONES)):
                raise ValueError(f"phones must be [batch, {T}, {len(PHONES)}], got {list(phones.shape)}")
            feats = torch.cat([feats, phones.to(feats) * mask.unsqueeze(-1).to(feats.dtype)], dim=-1)
        return feats, mask

    def project(self, features, mask):
        m = mask.unsqueeze(-1).to(features.dtype)
        if self.training and self.cfg.mel_dropout > 0:  # whole clips heard through their phones only
            keep = (torch.rand(features.shape[0], 1, 1, device=features.device) >= self.cfg.mel_dropout).to(features.dtype)
            n = self.cfg.sub_frames * self.cfg.n_mels
            features = torch.cat([features[..., :n] * keep, features[..., n:]], dim=-1)
        h = F.gelu(self.input_proj(features)) * m
        for conv in self.convs:  # residual convs; re-masked so zero padding matches a lone clip
            h = (h + F.gelu(conv(h.transpose(1, 2)).transpose(1, 2))) * m
        if self.transformer is not None:
            h = self.transformer(self.pos(h), mask)
        return h * m


_AUDIO_MODEL_TYPES = ("wav2vec2", "hubert", "wavlm", "data2vec-audio", "wav2vec2-conformer", "unispeech", "unispeech-sat")


class Wav2Vec2AudioEncoder(AudioEncoder):
    """A frozen local self-supervised speech model + a trainable Linear projection to out_dim.

    The backbone is kept out of this module's parameters and state_dict (checkpoints store the
    projection only; the config names the folder), but it follows ``.to(device)``.
    """

    def __init__(self, cfg: AudioEncoderConfig):
        super().__init__(cfg)
        folder = Path(cfg.model_dir)
        if not (folder / "config.json").is_file():
            raise FileNotFoundError(f"{folder}: not a Hugging Face model folder (no config.json); "
                                    "the wav2vec2 encoder only loads local folders")
        model_type = json.loads((folder / "config.json").read_text()).get("model_type")
        if model_type not in _AUDIO_MODEL_TYPES:
            raise ValueError(f"{folder}/config.json: model_type {model_type!r} is not a speech encoder "
                             f"({', '.join(_AUDIO_MODEL_TYPES)})")
        from transformers import AutoModel

        backbone = AutoModel.from_pretrained(str(folder), local_files_only=True)
        backbone.eval()
        for p in backbone.parameters():
            p.requires_grad_(False)
        self._backbone = [backbone]  # a list hides it from nn.Module registration
        conf = backbone.config
        self.stride = int(np.prod(conf.conv_stride))
        self.receptive_field = self._receptive_field(conf.conv_kernel, conf.conv_stride)
        self.feature_rate = cfg.sample_rate / self.stride
        pre = folder / "preprocessor_config.json"
        self.normalize = bool(json.loads(pre.read_text()).get("do_normalize", True)) if pre.is_file() else True
        self.frozen_dim = int(conf.hidden_size)
        self.projection = nn.Linear(self.frozen_dim, cfg.out_dim)
        self._key = self._make_key(folder)

    @staticmethod
    def _receptive_field(kernels, strides) -> int:
        rf, jump = 1, 1
        for k, s in zip(kernels, strides):
            rf += (k - 1) * jump
            jump *= s
        return rf

    def _make_key(self, folder: Path) -> str:
        h = hashlib.sha1((folder / "config.json").read_bytes())
        for f in sorted(folder.glob("*.safetensors")) + sorted(folder.glob("*.bin")):
            st = f.stat()
            h.update(f"{f.name}|{st.st_size}|{st.st_mtime_ns}".encode())
        return f"wav2vec2|{folder.resolve()}|{h.hexdigest()[:16]}|layer={self.cfg.layer}|fps={self.fps}|norm={self.normalize}"

    @property
    def backbone(self):
        return self._backbone[0]

    @property
    def feature_key(self) -> str:
        return self._key

    def _apply(self, fn, *args, **kwargs):
        super()._apply(fn, *args, **kwargs)
        self.backbone._apply(fn, *args, **kwargs)
        return self

    def train(self, mode: bool = True):
        super().train(mode)
        self.backbone.eval()  # frozen: never dropout, whatever mode the rest is in
        return self

    @torch.no_grad()
    def _encode_one(self, samples: torch.Tensor, frames: int) -> torch.Tensor:
        if samples.shape[0] < self.receptive_field:  # the conv front end needs one full window
            samples = F.pad(samples, (0, self.receptive_field - samples.shape[0]))
        x = samples.float()
        if self.normalize:
            x = (x - x.mean()) / torch.sqrt(x.var(unbiased=False) + 1e-7)
        param = next(self.backbone.parameters())
        out = self.backbone(x[None].to(param.device, param.dtype), output_hidden_states=self.cfg.layer is not None)
        hidden = out.last_hidden_state if self.cfg.layer is None else out.hidden_states[self.cfg.layer]
        return align_to_frames(hidden.float(), self.feature_rate, self.fps, frames)[0]

    def encode_frozen(self, audio, lengths=None, num_frames=None, phones=None):  # phones: mel only
        lengths, frames, T, mask = self._frame_layout(audio, lengths, num_frames)
        feats = audio.new_zeros(audio.shape[0], T, self.frozen_dim, dtype=torch.float32)
        for b in range(audio.shape[0]):  # one clip at a time: padding must not change its features
            feats[b, :int(frames[b])] = self._encode_one(audio[b, :int(lengths[b])], int(frames[b]))
        return feats, mask

    def project(self, features, mask):
        return self.projection(features) * mask.unsqueeze(-1).to(features.dtype)


def build_audio_encoder(cfg: AudioEncoderConfig) -> AudioEncoder:
    cfg.validate()
    if cfg.kind == "mel":
        return MelAudioEncoder(cfg)
    return Wav2Vec2AudioEncoder(cfg)
