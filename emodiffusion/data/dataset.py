"""The PyTorch view of a corpus: random crops, padding masks, a feature cache for frozen encoders.

Frame k of a clip sits at time k / fps, so frames [s, s + L) pair with audio samples
[s * hop, (s + L) * hop) where hop = sample_rate / fps (640 at 16 kHz and 25 fps).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch.utils.data import Dataset

from emodiffusion import fileio
from emodiffusion.audio.phones import PHONES, RECOGNISER, phone_posteriors
from emodiffusion.data.corpus import Corpus, CorpusError
from emodiffusion.emotions import EMOTIONS
from emodiffusion.timing import FPS, SAMPLE_RATE, WINDOW_FRAMES

FeatureFn = Callable[[np.ndarray], np.ndarray]  # 16 kHz mono -> [frames, D] on the animation grid


class FeatureCache:
    """Per-clip features of a frozen audio encoder, on disk, keyed by encoder and audio file.

    The key covers the encoder (``feature_key``, e.g. the model folder and its config hash) and
    the audio file's path, size and modification time, so a changed file is recomputed.
    """

    def __init__(self, cache_dir: str | Path, feature_key: str):
        self.dir = Path(cache_dir) / hashlib.sha1(feature_key.encode()).hexdigest()[:16]
        self.feature_key = feature_key

    def _path(self, clip_id: str, audio_path: Path) -> Path:
        st = audio_path.stat()
        tag = hashlib.sha1(f"{audio_path.resolve()}|{st.st_size}|{st.st_mtime_ns}".encode()).hexdigest()[:12]
        return self.dir / f"{clip_id}-{tag}.npy"

    def get(self, clip_id: str, audio_path: Path, compute: Callable[[], np.ndarray]) -> np.ndarray:
        path = self._path(clip_id, audio_path)
        if path.exists():
            return fileio.read_npy(path)
        feats = np.asarray(compute(), dtype=np.float32)
        self.dir.mkdir(parents=True, exist_ok=True)
        fileio.write_npy(path, feats, overwrite=True)  # a concurrent writer produced the same values
        return feats


class ClipDataset(Dataset):
    """Clips of one split as tensors, cropped to at most ``max_frames``.

    crop: "random" (a random window per access, seeded by ``seed`` and ``set_epoch``),
    "start" (the first ``max_frames``), or "none" (whole clips; ``max_frames`` ignored).
    """

    def __init__(
        self,
        corpus_dir: str | Path,
        split: str = "train",
        *,
        max_frames: int | None = WINDOW_FRAMES,
        crop: str = "random",
        seed: int = 0,
        feature_fn: FeatureFn | None = None,
        feature_key: str | None = None,
        cache_dir: str | Path | None = None,
        preload: bool = True,
        phones: bool = False,
    ):
        if crop not in ("random", "start", "none"):
            raise ValueError(f"crop must be 'random', 'start' or 'none', not {crop!r}")
        self.corpus = Corpus(corpus_dir)
        self.records = self.corpus.split(split)
        if not self.records:
            raise CorpusError(f"{corpus_dir}: split {split!r} has no clips")
        self.fps = float(self.corpus.meta.get("fps", FPS))
        self.sample_rate = int(self.corpus.meta.get("sample_rate", SAMPLE_RATE))
        self.hop = self.sample_rate / self.fps
        if abs(self.hop - round(self.hop)) > 1e-9:
            raise CorpusError(f"{corpus_dir}: sample rate {self.sample_rate} is not a whole number of samples per frame at {self.fps} fps")
        self.hop = int(round(self.hop))
        self.max_frames = None if crop == "none" else max_frames
        self.crop = crop
        self.seed = seed
        self.epoch = 0
        self.feature_fn = feature_fn
        self.cache = None
        if feature_fn is not None:
            if feature_key is None or cache_dir is None:
                raise ValueError("feature_fn needs feature_key and cache_dir (features are cached on disk)")
            self.cache = FeatureCache(cache_dir, feature_key)
        self.phone_cache = None  # phone posteriors of each whole clean clip, cropped as the frames are
        if phones:
            if cache_dir is None:
                raise ValueError("phones=True (model.audio.phones) needs a cache_dir for the phone tracks (data.cache_dir)")
            if self.sample_rate != SAMPLE_RATE:
                raise CorpusError(f"{corpus_dir}: model.audio.phones needs {SAMPLE_RATE} Hz audio, the corpus has {self.sample_rate} Hz")
            self.phone_cache = FeatureCache(cache_dir, f"phones|{RECOGNISER}|fps={self.fps}")
        # Corpora of the paper's size (~2,000 x 4 s) fit in memory easily: load once.
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.preload = preload

    def set_epoch(self, epoch: int) -> None:
        """Make random crops differ per epoch yet be reproducible (and resumable)."""
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.records)

    def _load(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        if i in self._cache:
            return self._cache[i]
        rec = self.records[i]
        bs = self.corpus.load_blendshapes(rec)
        audio = self.corpus.load_audio(rec)
        if self.preload:
            self._cache[i] = (bs, audio)
        return bs, audio

    def _features(self, i: int, audio: np.ndarray, frames: int) -> np.ndarray:
        rec = self.records[i]
        feats = self.cache.get(rec.id, self.corpus.path(rec.audio), lambda: self.feature_fn(audio))
        if abs(feats.shape[0] - frames) > 1:
            raise CorpusError(f"clip {rec.id}: encoder gave {feats.shape[0]} feature frames for {frames} animation frames")
        if feats.shape[0] < frames:  # one frame short at the end: repeat the last
            feats = np.concatenate([feats, feats[-1:]], axis=0)
        return feats[:frames]

    def __getitem__(self, i: int) -> dict:
        rec = self.records[i]
        bs, audio = self._load(i)
        n = bs.shape[0]
        start, length = 0, n
        if self.max_frames is not None and n > self.max_frames:
            length = self.max_frames
            if self.crop == "random":
                rng = np.random.default_rng((self.seed, self.epoch, i))
                start = int(rng.integers(0, n - length + 1))
        clip = audio[start * self.hop:(start + length) * self.hop]
        if clip.shape[0] < length * self.hop:  # the audio may end up to a frame early
            clip = np.pad(clip, (0, length * self.hop - clip.shape[0]))
        emo = EMOTIONS.index(rec.emotion) if rec.emotion is not None else -1
        item = {
            "id": rec.id,
            "audio": torch.from_numpy(np.ascontiguousarray(clip, dtype=np.float32)),
            "blendshapes": torch.from_numpy(np.ascontiguousarray(bs[start:start + length])),
            "emotion": torch.tensor(emo, dtype=torch.long),
            "intensity": torch.tensor(rec.intensity if rec.intensity is not None else 1.0, dtype=torch.float32),
            "start": start,
        }
        if self.feature_fn is not None:
            feats = self._features(i, audio, n)
            item["features"] = torch.from_numpy(np.ascontiguousarray(feats[start:start + length]))
        if self.phone_cache is not None:
            track = self.phone_cache.get(rec.id, self.corpus.path(rec.audio),
                                         lambda: phone_posteriors(audio, n, self.fps, where=f"clip {rec.id}"))
            if track.shape != (n, len(PHONES)):
                raise CorpusError(f"clip {rec.id}: its cached phone track in {self.phone_cache.dir} has shape {track.shape}, "
                                  f"expected ({n}, {len(PHONES)}); delete that folder to decode again")
            item["phones"] = torch.from_numpy(np.ascontiguousarray(track[start:start + length]))
        return item


def collate_clips(items: list[dict]) -> dict:
    """Pad a list of items to the longest; ``mask`` is True at valid frames."""
    lengths = torch.tensor([it["blendshapes"].shape[0] for it in items], dtype=torch.long)
    L = int(lengths.max())
    B = len(items)
    C = items[0]["blendshapes"].shape[1]
    hop = items[0]["audio"].shape[0] // max(items[0]["blendshapes"].shape[0], 1)
    bs = torch.zeros(B, L, C)
    audio = torch.zeros(B, L * hop)
    mask = torch.zeros(B, L, dtype=torch.bool)
    for b, it in enumerate(items):
        n = it["blendshapes"].shape[0]
        bs[b, :n] = it["blendshapes"]
        audio[b, : it["audio"].shape[0]] = it["audio"]
        mask[b, :n] = True
    out = {
        "ids": [it["id"] for it in items],
        "audio": audio,
        "blendshapes": bs,
        "mask": mask,
        "lengths": lengths,
        "emotion": torch.stack([it["emotion"] for it in items]),
        "intensity": torch.stack([it["intensity"] for it in items]),
    }
    for key in ("features", "phones"):  # per-frame inputs beside the audio, zero-padded
        if key in items[0]:
            feats = torch.zeros(B, L, items[0][key].shape[1])
            for b, it in enumerate(items):
                feats[b, : it[key].shape[0]] = it[key]
            out[key] = feats
    return out
