import numpy as np

from emodiffusion.data.corpus import Corpus
from emodiffusion.models.baselines.mean_face import MeanFaceBaseline
from tests.helpers import make_tiny_corpus


def test_mean_face_fits_per_emotion_means(tmp_path):
    corpus = Corpus(make_tiny_corpus(tmp_path / "c", n_clips=6))
    base = MeanFaceBaseline.fit(corpus)
    train = corpus.split("train")
    rec = train[1]
    expected = corpus.load_blendshapes(rec).mean(0)  # one clip per emotion in the tiny corpus
    pred = base.predict(np.zeros(640 * 5), 5, record=rec)
    assert pred.shape == (5, 51)
    np.testing.assert_allclose(pred[0], expected, rtol=1e-5)
    np.testing.assert_allclose(pred[0], pred[-1])
    base.save(tmp_path / "m.json")
    again = MeanFaceBaseline.load(tmp_path / "m.json")
    np.testing.assert_allclose(again.predict(None, 3, record=rec), base.predict(None, 3, record=rec))
