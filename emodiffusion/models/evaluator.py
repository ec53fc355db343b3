"""An emotion evaluator for the metrics, kept apart from the Emotion Adapter on purpose.

The Emotion Adapter steers training; if the same network judged the results, a model could score
by fitting its own adapter. The evaluator therefore has another architecture (temporal
convolutions and mean/max pooling, no attention), its own seed, and is trained on ground-truth
upper-face motion only. Its accuracy on the ground truth of the test split is the ceiling the
generated faces are read against.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from emodiffusion.blendshapes import DEFAULT_REGIONS
from emodiffusion.data.corpus import Corpus
from emodiffusion.emotions import EMOTIONS, NUM_EMOTIONS
from emodiffusion.timing import WINDOW_FRAMES

KIND = "emotion-evaluator"


@dataclass
class EvaluatorConfig:
    hidden: int = 64
    kernel: int = 5
    layers: int = 3
    crop_frames: int = WINDOW_FRAMES
    epochs: int = 30
    batch_size: int = 32
    lr: float = 2e-3
    seed: int = 12345          # deliberately not the adapter's seed


class EmotionEvaluator(nn.Module):
    def __init__(self, cfg: EvaluatorConfig | None = None):
        super().__init__()
        self.cfg = cfg or EvaluatorConfig()
        c = self.cfg
        chans = len(DEFAULT_REGIONS.upper)
        blocks, width = [], chans
        for _ in range(c.layers):
            blocks += [nn.Conv1d(width, c.hidden, c.kernel, padding=c.kernel // 2), nn.GELU()]
            width = c.hidden
        self.convs = nn.Sequential(*blocks)
        self.head = nn.Linear(2 * c.hidden, NUM_EMOTIONS)

    def forward(self, upper: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """upper [B, T, 19], mask [B, T] (True = valid) -> logits [B, 9]."""
        m = mask.unsqueeze(-1).to(upper.dtype)
        h = (upper * m).transpose(1, 2)
        keep = m.transpose(1, 2)
        for layer in self.convs:
            h = layer(h)
            if isinstance(layer, nn.Conv1d):
                h = h * keep  # padded frames stay zero: a clip scores the same alone or padded
        h = h.transpose(1, 2)
        mean = (h * m).sum(1) / m.sum(1).clamp(min=1)
        mx = h.masked_fill(~mask.unsqueeze(-1), float("-inf")).amax(1)
        return self.head(torch.cat([mean, mx], dim=-1))

    @torch.no_grad()
    def classify(self, seq: np.ndarray) -> int:
        """Emotion index of one [T, 51] sequence."""
        self.eval()
        upper = torch.from_numpy(np.asarray(seq, np.float32)[:, list(DEFAULT_REGIONS.upper)])[None]
        return int(self(upper, torch.ones(upper.shape[:2], dtype=torch.bool)).argmax(-1))

    def save(self, path, *, overwrite: bool = False) -> None:
        from emodiffusion.checkpoint import save_module

        save_module(path, self, kind=KIND, config=asdict(self.cfg), overwrite=overwrite)

    @classmethod
    def load(cls, path) -> "EmotionEvaluator":
        from emodiffusion.checkpoint import load_module, read_sidecar

        meta = read_sidecar(path, kind=KIND)
        model = cls(EvaluatorConfig(**meta["config"]))
        load_module(path, model, kind=KIND)
        return model.eval()


def _labelled(corpus: Corpus, split: str):
    out = []
    for r in corpus.split(split):
        if r.emotion is None:
            continue
        bs = corpus.load_blendshapes(r)[:, list(DEFAULT_REGIONS.upper)]
        out.append((torch.from_numpy(bs), EMOTIONS.index(r.emotion)))
    if not out:
        raise ValueError(f"{corpus.root}: split {split!r} has no clips with an emotion label")
    return out


def train_evaluator(corpus: Corpus, cfg: EvaluatorConfig | None = None, *, split: str = "train") -> EmotionEvaluator:
    """Fit on ground-truth upper faces with random crops; deterministic for the config's seed."""
    cfg = cfg or EvaluatorConfig()
    torch.manual_seed(cfg.seed)
    gen = np.random.default_rng(cfg.seed)
    data = _labelled(corpus, split)
    model = EmotionEvaluator(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr)
    lossf = nn.CrossEntropyLoss()
    model.train()
    for _ in range(cfg.epochs):
        order = gen.permutation(len(data))
        for b in range(0, len(order), cfg.batch_size):
            items = [data[i] for i in order[b:b + cfg.batch_size]]
            L = min(cfg.crop_frames, max(x.shape[0] for x, _ in items))
            x = torch.zeros(len(items), L, items[0][0].shape[1])
            mask = torch.zeros(len(items), L, dtype=torch.bool)
            for i, (seq, _) in enumerate(items):
                n = min(L, seq.shape[0])
                s = int(gen.integers(0, seq.shape[0] - n + 1))
                x[i, :n], mask[i, :n] = seq[s:s + n], True
            y = torch.tensor([lab for _, lab in items])
            loss = lossf(model(x, mask), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
    return model.eval()


def accuracy_on(model: EmotionEvaluator, corpus: Corpus, split: str = "test") -> float:
    data = _labelled(corpus, split)
    hits = sum(int(model.classify(_full(seq)) == lab) for seq, lab in data)
    return hits / len(data)


def _full(upper: torch.Tensor) -> np.ndarray:
    """[T, 19] upper face -> [T, 51] with the mouth at rest (what ``classify`` takes)."""
    out = np.zeros((upper.shape[0], 51), np.float32)
    out[:, list(DEFAULT_REGIONS.upper)] = upper.numpy()
    return out
