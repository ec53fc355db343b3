import numpy as np
import pytest

from emodiffusion.data.corpus import Corpus
from emodiffusion.evaluate import evaluate, format_markdown
from emodiffusion.models.baselines.mean_face import MeanFaceBaseline
from tests.helpers import make_tiny_corpus


class Oracle:
    name = "oracle"

    def __init__(self, corpus):
        self.corpus = corpus

    def predict(self, audio, frames, *, record=None, seed=0):
        return self.corpus.load_blendshapes(record)


class Noisy(Oracle):
    name = "noisy"

    def predict(self, audio, frames, *, record=None, seed=0):
        rng = np.random.default_rng(seed)
        return super().predict(audio, frames, record=record) + rng.normal(0, 0.05, (frames, 51))


def test_evaluate_orders_oracle_noisy_and_mean_face(tmp_path):
    corpus = Corpus(make_tiny_corpus(tmp_path / "c", n_clips=12))
    res = [evaluate(p, corpus, "train", seeds=[0, 1, 2])
           for p in (Oracle(corpus), Noisy(corpus), MeanFaceBaseline.fit(corpus))]
    fbe = [r["summary"]["FBE"]["mean"] for r in res]
    assert fbe[0] == 0 and 0 < fbe[1] < fbe[2]
    assert res[1]["summary"]["FBE"]["ci95"] > 0 and res[0]["summary"]["FBE"]["ci95"] == 0
    table = format_markdown(res)
    assert table.count("\n") == 5 and "| oracle | 3 |" in table and "±" in table
    assert table.splitlines()[0].endswith("| diversity | multimodality |")


def test_evaluate_reports_one_to_many_spread(tmp_path):
    corpus = Corpus(make_tiny_corpus(tmp_path / "c", n_clips=12))
    oracle, noisy = (evaluate(p, corpus, "train", seeds=[0, 1, 2]) for p in (Oracle(corpus), Noisy(corpus)))
    # the oracle gives the same sequence for every seed: no multimodality, the truth's diversity
    assert oracle["spread"]["multimodality"] == 0.0
    assert oracle["spread"]["diversity"] == pytest.approx(oracle["spread"]["diversity_gt"])
    assert noisy["spread"]["multimodality"] > 0.0
    single = evaluate(Oracle(corpus), corpus, "train", seeds=[0])
    assert np.isnan(single["spread"]["multimodality"])


def test_emotion_accuracy_interval_is_a_proportions_inside_0_1():
    """Before: mean +- Student-t half-width over 2 seeds gave 'emotion acc 0.250 +- 3.177'."""
    from emodiffusion.evaluate import format_markdown
    from emodiffusion.metrics import proportion_interval

    low, high = proportion_interval(1, 4)
    assert (round(low, 3), round(high, 3)) == (0.046, 0.699)        # Wilson, z = 1.96
    assert proportion_interval(0, 4)[0] == 0.0 and proportion_interval(4, 4)[1] == 1.0
    for hits, n in ((0, 1), (1, 2), (7, 9), (50, 100)):
        lo, hi = proportion_interval(hits, n)
        assert 0.0 <= lo <= hits / n <= hi <= 1.0
    summary = {"emotion_acc": {"mean": 0.25, "ci95": 3.177, "n": 2, "low": low, "high": high, "trials": 4}}
    table = format_markdown([{"predictor": "p", "seeds": [0, 1], "summary": summary}])
    assert "0.250 [0.05, 0.70]" in table and "3.177" not in table
