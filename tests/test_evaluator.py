import numpy as np
import torch

from emodiffusion.blendshapes import DEFAULT_REGIONS, channel_index
from emodiffusion.data.corpus import Corpus, CorpusWriter
from emodiffusion.emotions import EMOTIONS
from emodiffusion.models.adapter import EmotionAdapter
from emodiffusion.models.evaluator import EmotionEvaluator, EvaluatorConfig, accuracy_on, train_evaluator


def separable_corpus(root, per_emotion=4, frames=40):
    """Each emotion raises its own pair of upper-face channels: a classifier can learn it."""
    rng = np.random.default_rng(0)
    upper = list(DEFAULT_REGIONS.upper)
    with CorpusWriter(root) as w:
        for e, name in enumerate(EMOTIONS):
            for k in range(per_emotion):
                bs = np.clip(rng.normal(0.1, 0.03, (frames, 51)), 0, 1).astype(np.float32)
                bs[:, upper[2 * e]] += 0.5
                bs[:, upper[(2 * e + 1) % 19]] += 0.3
                split = "test" if k == 0 else "train"
                w.add(f"{name}{k}", np.zeros(frames * 640, np.float32), bs, split=split, emotion=name)
    return Corpus(root)


def test_evaluator_learns_and_round_trips(tmp_path):
    corpus = separable_corpus(tmp_path / "c")
    model = train_evaluator(corpus, EvaluatorConfig(epochs=40, hidden=32))
    assert accuracy_on(model, corpus, "test") >= 0.8  # chance is 1/9
    model.save(tmp_path / "ev")
    again = EmotionEvaluator.load(tmp_path / "ev")
    x = corpus.load_blendshapes(corpus.split("test")[3])
    assert again.classify(x) == model.classify(x)


def test_evaluator_is_not_the_adapter():
    ev = EmotionEvaluator()
    assert not any(isinstance(m, torch.nn.MultiheadAttention) for m in ev.modules())
    assert type(ev) is not EmotionAdapter and EvaluatorConfig().seed != 0
    mask = torch.ones(2, 30, dtype=torch.bool)
    mask[1, 20:] = False
    x = torch.rand(2, 30, 19)
    y = x.clone()
    y[1, 20:] = 5.0  # padded frames must not change the logits
    torch.testing.assert_close(ev(x, mask), ev(y, mask))
