"""The floor: the mean face of each emotion, held still for the whole clip.

It is given the clip's true emotion label (an oracle the real models do not get), so it shows how
much of the error a model removes beyond knowing the emotion: to be useful a model must beat it on
both the mouth (which the mean face cannot move) and the upper face.
"""

from __future__ import annotations

import numpy as np

from emodiffusion import fileio
from emodiffusion.blendshapes import MODEL_51
from emodiffusion.data.corpus import ClipRecord, Corpus
from emodiffusion.emotions import EMOTIONS


class MeanFaceBaseline:
    name = "mean-face"

    def __init__(self, means: dict[str, np.ndarray], overall: np.ndarray):
        self.means = means
        self.overall = overall

    @classmethod
    def fit(cls, corpus: Corpus, split: str = "train") -> "MeanFaceBaseline":
        sums: dict[str, np.ndarray] = {}
        counts: dict[str, int] = {}
        total, n_total = np.zeros(len(MODEL_51)), 0
        for rec in corpus.split(split):
            bs = corpus.load_blendshapes(rec).astype(np.float64)
            total += bs.sum(0)
            n_total += bs.shape[0]
            if rec.emotion is not None:
                sums[rec.emotion] = sums.get(rec.emotion, 0) + bs.sum(0)
                counts[rec.emotion] = counts.get(rec.emotion, 0) + bs.shape[0]
        if n_total == 0:
            raise ValueError(f"{corpus.root}: split {split!r} has no frames to fit the mean face on")
        return cls({e: (sums[e] / counts[e]).astype(np.float32) for e in sums},
                   (total / n_total).astype(np.float32))

    def predict(self, audio: np.ndarray, frames: int, *, record: ClipRecord | None = None, seed: int = 0) -> np.ndarray:
        face = self.means.get(record.emotion, self.overall) if record is not None else self.overall
        return np.repeat(face[None, :], frames, axis=0)

    def save(self, path, *, overwrite: bool = False) -> None:
        fileio.write_json(path, {"kind": self.name, "channels": list(MODEL_51),
                                 "overall": self.overall.tolist(),
                                 "means": {e: m.tolist() for e, m in self.means.items()}}, overwrite=overwrite)

    @classmethod
    def load(cls, path) -> "MeanFaceBaseline":
        import json

        d = json.loads(open(path).read())
        if d.get("kind") != cls.name or d.get("channels") != list(MODEL_51):
            raise ValueError(f"{path}: not a mean-face baseline over the model's 51 channels")
        unknown = set(d["means"]) - set(EMOTIONS)
        if unknown:
            raise ValueError(f"{path}: unknown emotion(s) {sorted(unknown)}")
        return cls({e: np.asarray(v, np.float32) for e, v in d["means"].items()}, np.asarray(d["overall"], np.float32))
