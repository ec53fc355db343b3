"""The emotion reader: what emotion the voice carries, per window, measured apart from the face.

    audio -> prosody.track (F0, energy, tilt every ``track_hop_s``)
          -> windows of ``window_s`` every ``hop_s`` -> prosody_features.windows_features
          -> standardised (training statistics, saved as buffers) -> small MLP
          -> probabilities over the nine emotions + an intensity in 0..1, per window
          -> smoothed over ``smooth_windows`` neighbouring windows -> EmotionTrack

The reader is its own small network (a few thousand weights), trained by
``tools/train_emotion_reader.py`` and saved next to the default checkpoint as
``emotion_reader.safetensors`` + ``.json`` (emodiffusion/checkpoint.py). Its design and measured
accuracy (synthetic held-out voices, and the real clips as counts) are in docs/model.md.
"""

from __future__ import annotations

import importlib.util
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from emodiffusion.animation import EmotionTrack
from emodiffusion.audio import prosody, prosody_features
from emodiffusion.emotions import NUM_EMOTIONS

KIND = "emotion-reader"
FILE_STEM = "emotion_reader"   # inside a pipeline folder


@dataclass
class ReaderConfig:
    mode: str = "normalised"   # prosody_features.MODES
    window_s: float = 2.0
    hop_s: float = 0.5
    hidden: int = 32
    smooth_windows: int = 3    # moving average over this many windows (odd; 1 = none)
    pitch: str = "autocorrelation"  # prosody.PITCH_TRACKERS (readers saved without it used "praat")
    track_hop_s: float = 0.02  # the tracks' step (docs/model.md, "The track step"; readers saved without it used 10 ms)

    def describe(self) -> str:
        """How results files name this reader's tracking: pitch tracker, track step, smoothing."""
        return f"{self.pitch} pitch, {self.track_hop_s * 1000:g} ms track, {self.smooth_windows}-window smoothing"

    def validate(self, where: str = "ReaderConfig") -> None:
        if self.mode not in prosody_features.MODES:
            raise ValueError(f"{where}.mode: must be one of {', '.join(prosody_features.MODES)}, got {self.mode!r}")
        if not (self.window_s > 0 and 0 < self.hop_s <= self.window_s):
            raise ValueError(f"{where}: need window_s > 0 and 0 < hop_s <= window_s")
        if self.pitch not in prosody.PITCH_TRACKERS:
            raise ValueError(f"{where}.pitch: must be one of {', '.join(prosody.PITCH_TRACKERS)}, got {self.pitch!r}")
        prosody.check_hop(self.track_hop_s, f"{where}.track_hop_s")
        if self.smooth_windows < 1 or self.smooth_windows % 2 == 0:
            raise ValueError(f"{where}.smooth_windows: must be an odd number >= 1, got {self.smooth_windows}")


def clip_features(audio: np.ndarray, sample_rate: int, cfg: ReaderConfig,
                  reference: prosody.SpeakerStats | None = None, where: str = "audio"):
    """(window (start, stop) list, features [N, F]) of one take."""
    wins, x = track_features(prosody.track(audio, sample_rate, pitch=cfg.pitch, hop_s=cfg.track_hop_s), cfg,
                             reference, where)
    return wins, x.astype(np.float32)


def track_features(tr: prosody.ProsodyTrack, cfg: ReaderConfig, reference: prosody.SpeakerStats | None = None,
                   where: str = "audio"):
    """(window list, float64 features [N, F]) of a take's prosody track, windowed as ``cfg`` reads
    it (training reads cached tracks through this too)."""
    take = prosody.SpeakerStats.of(tr, where)
    wins = prosody_features.reader_windows(tr.duration, cfg.window_s, cfg.hop_s)
    return wins, prosody_features.windows_features(tr, wins, mode=cfg.mode, speaker=reference, take=take)


def reference_stats(audio: np.ndarray, sample_rate: int, cfg: ReaderConfig, where: str = "reference") -> prosody.SpeakerStats:
    """A neutral clip of the same voice -> the levels the normalised features are taken against,
    tracked as the reader ``cfg`` tracks (its pitch tracker and step), so they are on its scale."""
    return prosody.SpeakerStats.of(prosody.track(audio, sample_rate, pitch=cfg.pitch, hop_s=cfg.track_hop_s), where)


def read_track(reader: "EmotionReader | None", audio: np.ndarray, sample_rate: int, *, reference=None,
               where: str = "audio") -> EmotionTrack | None:
    """The emotion track of a take (``reference``: a neutral clip of the same voice at the same
    rate); None without a reader or without voiced speech to read."""
    if reader is None:
        return None
    ref = None if reference is None else reference_stats(reference, sample_rate, reader.cfg, where=f"{where}: reference")
    try:
        return reader.read(audio, sample_rate, reference=ref, where=where)
    except prosody.ProsodyError:
        return None


def smooth(values: np.ndarray, k: int) -> np.ndarray:
    """Centred moving average over k rows (shorter at the ends, so no padding value leaks in)."""
    if k <= 1 or len(values) <= 1:
        return values
    c = np.cumsum(np.concatenate([np.zeros((1,) + values.shape[1:]), values]), axis=0)
    n = len(values)
    lo = np.clip(np.arange(n) - k // 2, 0, n)
    hi = np.clip(np.arange(n) + k // 2 + 1, 0, n)
    return (c[hi] - c[lo]) / (hi - lo).reshape((-1,) + (1,) * (values.ndim - 1))


class EmotionReader(nn.Module):
    """Window features [B, F] -> (logits [B, 9], intensity [B] in 0..1)."""

    def __init__(self, cfg: ReaderConfig | None = None):
        super().__init__()
        self.cfg = cfg or ReaderConfig()
        self.cfg.validate()
        self.register_buffer("feat_mean", torch.zeros(prosody_features.NUM_FEATURES))
        self.register_buffer("feat_std", torch.ones(prosody_features.NUM_FEATURES))
        h = self.cfg.hidden
        self.net = nn.Sequential(nn.Linear(prosody_features.NUM_FEATURES, h), nn.GELU(), nn.Dropout(0.1),
                                 nn.Linear(h, h), nn.GELU(), nn.Linear(h, NUM_EMOTIONS + 1))

    def set_normaliser(self, x: np.ndarray) -> None:
        x = torch.as_tensor(x, dtype=torch.float32)
        self.feat_mean.copy_(x.mean(0))
        self.feat_std.copy_(x.std(0).clamp_min(1e-3))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.net((x - self.feat_mean) / self.feat_std)
        return out[:, :NUM_EMOTIONS], torch.sigmoid(out[:, NUM_EMOTIONS])

    @torch.no_grad()
    def read(self, audio: np.ndarray, sample_rate: int, *, reference: prosody.SpeakerStats | None = None,
             where: str = "audio") -> EmotionTrack:
        """The emotion track of one take: window centres, smoothed probabilities and intensity."""
        self.eval()
        wins, x = clip_features(audio, sample_rate, self.cfg, reference, where)
        logits, inten = self(torch.from_numpy(x))
        # .double() first: under bf16 autocast the outputs are bfloat16, which numpy cannot take
        probs = smooth(torch.softmax(logits.double(), -1).numpy(), self.cfg.smooth_windows)
        inten = smooth(inten.double().numpy(), self.cfg.smooth_windows)
        times = np.array([(a + b) / 2 for a, b in wins])
        return EmotionTrack(times.astype(np.float32), probs.astype(np.float32), inten.astype(np.float32))

    def save(self, path, *, extra: dict | None = None, overwrite: bool = False) -> None:
        from emodiffusion.checkpoint import save_module

        save_module(path, self, kind=KIND, config=asdict(self.cfg), extra=extra, overwrite=overwrite)

    @classmethod
    def load(cls, path) -> "EmotionReader":
        from emodiffusion.checkpoint import CheckpointError, load_module, read_sidecar

        meta = read_sidecar(path, kind=KIND)
        config = meta.get("config")
        if not isinstance(config, dict):
            raise CheckpointError(f"{path}: field 'config' must be an object of ReaderConfig's fields, got {config!r}")
        # readers saved before the numpy tracker have no "pitch" key: they were trained on Praat's;
        # those saved before the track step became a setting have no "track_hop_s": 10 ms
        try:
            cfg = ReaderConfig(**{"pitch": "praat", "track_hop_s": prosody.HOP_S, **config})
            cfg.validate(f"{path}: config")
        except (TypeError, ValueError) as exc:
            raise CheckpointError(f"{path}: field 'config' does not fit ReaderConfig ({exc})") from None
        if cfg.pitch == "praat" and importlib.util.find_spec("parselmouth") is None:
            raise CheckpointError(f"{path}: this reader was trained on Praat's pitch (config.pitch = 'praat'), "
                                  "which needs praat-parselmouth: pip install 'emodiffusion[praat]', or retrain it "
                                  "with tools/train_emotion_reader.py (the project's own tracker)")
        model = cls(cfg)
        load_module(path, model, kind=KIND)
        return model.eval()


def load_for_pipeline(folder: str | Path) -> EmotionReader | None:
    """The reader shipped in a pipeline folder, or None when the folder has none."""
    from emodiffusion.checkpoint import checkpoint_paths

    stem = Path(folder) / FILE_STEM
    return EmotionReader.load(stem) if checkpoint_paths(stem)[1].is_file() else None
