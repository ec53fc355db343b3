import numpy as np
import pytest
import torch

from emodiffusion.data.dataset import ClipDataset, collate_clips
from emodiffusion.emotions import EMOTIONS
from tests.helpers import make_tiny_corpus


def test_random_crop_alignment_and_reproducibility(tmp_path):
    root = make_tiny_corpus(tmp_path / "c", frames=60)
    ds = ClipDataset(root, "train", max_frames=20, crop="random", seed=3)
    full = ClipDataset(root, "train", crop="none")
    for i in range(len(ds)):
        it, whole = ds[i], full[i]
        s = it["start"]
        assert it["blendshapes"].shape == (20, 51) and it["audio"].shape == (20 * 640,)
        assert torch.equal(it["blendshapes"], whole["blendshapes"][s:s + 20])
        assert torch.equal(it["audio"], whole["audio"][s * 640:(s + 20) * 640])
        assert torch.equal(ds[i]["blendshapes"], it["blendshapes"])  # same epoch, same crop
    starts = []
    for e in range(6):
        ds.set_epoch(e)
        starts.append(ds[0]["start"])
    assert len(set(starts)) > 1


def test_collate_pads_with_mask(tmp_path):
    root = make_tiny_corpus(tmp_path / "c", frames=30)
    ds = ClipDataset(root, "train", crop="none")
    batch = collate_clips([ds[0], ds[1]])
    assert batch["blendshapes"].shape == (2, 37, 51) and batch["audio"].shape == (2, 37 * 640)
    assert batch["mask"][0].sum() == 30 and batch["mask"][1].sum() == 37
    assert torch.all(batch["blendshapes"][0, 30:] == 0)
    assert batch["emotion"].tolist() == [EMOTIONS.index("neutral"), EMOTIONS.index("angry")]


def test_feature_cache_computes_once(tmp_path):
    root = make_tiny_corpus(tmp_path / "c", frames=30)
    calls = []

    def feature_fn(audio):
        calls.append(len(audio))
        return np.stack([audio.reshape(-1, 640).std(1)] * 4, axis=1)

    ds = ClipDataset(root, "train", crop="none", feature_fn=feature_fn, feature_key="std-v1", cache_dir=tmp_path / "cache")
    a = ds[0]["features"]
    ds2 = ClipDataset(root, "train", crop="none", feature_fn=feature_fn, feature_key="std-v1", cache_dir=tmp_path / "cache")
    b = ds2[0]["features"]
    assert len(calls) == 1 and torch.equal(a, b) and a.shape == (30, 4)
    batch = collate_clips([ds[0], ds[1]])
    assert batch["features"].shape == (2, 37, 4)
    with pytest.raises(ValueError, match="feature_key"):
        ClipDataset(root, "train", feature_fn=feature_fn)
