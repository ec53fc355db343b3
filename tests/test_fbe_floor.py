"""benchmarks/fbe_floor.py re-renders test clips exactly and scores a perfect model's FBE."""

import json
import sys
from pathlib import Path

import pytest

from emodiffusion.data.synth.generate import SynthConfig, generate_corpus

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import fbe_floor  # noqa: E402


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "c"
    # 60 clips: the 6 test clips sit in the second generator block, so the re-rendering must
    # replay the block from its start in a fresh process to reproduce them
    generate_corpus(root, SynthConfig(clips=60, seed=3), workers=2)
    return root


def test_floor_reproduces_the_clips_and_a_perfect_mouth_scores_zero(corpus, tmp_path):
    out = tmp_path / "floor"
    assert fbe_floor.main(["--corpus", str(corpus), "--draws", "3", "--out", str(out)]) == 0
    res = json.loads(out.with_suffix(".json").read_text())
    assert res["clips"] == 6
    rows = res["results"]
    sampler = rows["ideal sampler (another performance of the same audio)"]
    central = rows["ideal deterministic (mean of 3 performances)"]
    mean_face = rows["per-emotion mean face (true label)"]
    assert sampler["mouth_FBE"] == pytest.approx(0.0, abs=1e-6)  # the mouth is a function of the audio
    assert 0 < central["upper_FBE"] < sampler["upper_FBE"]        # the centre beats a draw
    assert mean_face["mouth_FBE"] > 0.05
    assert "| ideal sampler" in out.with_suffix(".md").read_text()


def test_a_corpus_without_the_generator_block_is_refused(tmp_path):
    from emodiffusion.data.corpus import CorpusWriter
    import numpy as np

    with CorpusWriter(tmp_path / "real", name="not synthetic") as w:
        w.add("a", np.zeros(6400, np.float32), np.zeros((10, 51), np.float32), split="test")
    with pytest.raises(SystemExit, match="not a synthetic corpus"):
        fbe_floor.main(["--corpus", str(tmp_path / "real"), "--out", str(tmp_path / "o")])
